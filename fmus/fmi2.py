"""The FMI 2 build of a facade (pythonfmu): every entry of a port quantity is a scalar variable.

``Fmi2Slave`` is the base a facade is joined with for an FMI 2 FMU (fmus/build.py writes the script:
``class FineMesh(FineMeshFacade, Fmi2Slave)``); its ports are ``Fmi2Ports``. Travels inside FMI 2 FMUs.
"""

import numpy as np
from pythonfmu import Boolean, DefaultExperiment, Fmi2Causality, Fmi2Variability, Integer, Real, String
from pythonfmu import Fmi2Slave as _Fmi2Slave
from pythonfmu.enums import Fmi2Status

from fmus.facade import OUTPUT, FacadeBase, PortVariables, fmi_causality, shaped_names

FMI_VERSION = 2


class Fmi2Ports(PortVariables):
    """Registers each quantity's entries as FMI 2 scalars that read and write the facade's arrays.

    It also takes over the slave's ``get_real``/``set_real``: pythonfmu calls a getter or setter per
    value, which for a port's vectors (135 to 18,225 values) cost more than the step. Runs of value
    references inside one registered block (a ``fields`` call) are copied as slices instead; anything
    else goes through its own getter or setter, as pythonfmu would.
    """

    KINDS, STRING = {"Real": Real, "Integer": Integer, "Boolean": Boolean}, String
    CAUSALITY, VARIABILITY = Fmi2Causality, Fmi2Variability

    def __init__(self, slave):
        super().__init__(slave)
        self.blocks = []  # (first value reference, size, owner, attribute, causality) of each fields call
        self._plans = {}
        slave.get_real, slave.set_real = self.get_real, self.set_real
        for kind in ("integer", "boolean"):  # pythonfmu's own, with the same hooks as Real values
            setattr(slave, f"get_{kind}", self._hooked_get(getattr(_Fmi2Slave, f"get_{kind}")))
            setattr(slave, f"set_{kind}", self._hooked_set(getattr(_Fmi2Slave, f"set_{kind}")))

    def _fields(self, owner, attr, specs, causality) -> dict:
        start, offset, refs = len(self.slave.vars), 0, {}
        for name, shape, description in specs:
            refs[name] = []
            for k, full in enumerate(shaped_names(name, shape)):
                at = offset + k
                getter = (lambda at=at: float(getattr(owner, attr)[at]))
                setter = (lambda v, at=at: getattr(owner, attr).__setitem__(at, v)) if causality != OUTPUT else None
                fmi = getattr(Fmi2Causality, fmi_causality(causality))
                # the quantity's description on its first entry only: on an n x n quantity it would otherwise
                # be written n^2 times (a 135-DOF port's region.S: 2.4 MB of a model description)
                refs[name].append(self._register(Real(full, causality=fmi, description=description if not k else None,
                                                      variability=self._variability(causality),
                                                      getter=getter, setter=setter)))
            offset += len(refs[name])
        self.blocks.append((start, offset, owner, attr, causality))
        return refs

    def _plan(self, vrs) -> list:
        """Segments (block, start, stop) of consecutive entries of one block, or (None, vr, None). Kept
        by (length, first, last) and checked by comparing the lists (pythonfmu passes a new list of
        the same references every call; comparing is cheaper than hashing it as a tuple)."""
        if not vrs:
            return []
        slot = (len(vrs), vrs[0], vrs[-1])
        hit = self._plans.get(slot)
        key = vrs if isinstance(vrs, list) else list(vrs)
        if hit is not None and hit[0] == key:
            return hit[1]
        key = list(key)
        plan = self._segments(np.asarray(key, dtype=np.int64))
        self._plans[slot] = (key, plan)
        return plan

    def _segments(self, refs) -> list:
        """The plan of ``refs`` in whole-array steps: a port's impedance is 18,225 references, whose
        first exchange (at a region switch, inside the haptic loop) took 20 ms one reference at a time."""
        starts = np.array([b[0] for b in self.blocks] or [0], dtype=np.int64)
        sizes = np.array([b[1] for b in self.blocks] or [0], dtype=np.int64)
        k = np.searchsorted(starts, refs, side="right") - 1
        offset = refs - starts[k]
        inside = (k >= 0) & (offset < sizes[k])
        joins = inside[1:] & inside[:-1] & (k[1:] == k[:-1]) & (offset[1:] == offset[:-1] + 1)
        first = np.flatnonzero(np.concatenate(([True], ~joins)))  # where each segment begins
        ends = np.append(first[1:], refs.size)
        return [(int(k[i]), int(offset[i]), int(offset[i]) + int(e - i)) if inside[i] else (None, int(refs[i]), None)
                for i, e in zip(first, ends)]

    def _real(self, vr):
        var = self.slave.vars[vr]
        if not isinstance(var, Real):
            raise TypeError(f"Variable with valueReference={vr} is not of type Real!")
        return var

    def get_real(self, vrs):
        self._prepare(vrs)
        out, block, values = [], None, None
        for k, a, b in self._plan(vrs):
            if k is None:
                out.append(float(self._real(a).getter()))
                continue
            if k != block:  # read once per call: an output's values may be a property that builds them
                _, _, owner, attr, _ = self.blocks[k]
                block, values = k, getattr(owner, attr)  # an array, or (an output) a list of floats
            out.extend(values[a:b] if type(values) is list else np.ravel(values)[a:b].tolist())
        return out

    def set_real(self, vrs, values):
        pos, array = 0, np.asarray(values, dtype=float)  # one conversion, then slices of it
        for k, a, b in self._plan(vrs):
            if k is None:
                self._real(a).setter(values[pos])
                pos += 1
            else:
                start, _, owner, attr, causality = self.blocks[k]
                if causality == OUTPUT:
                    raise TypeError(f"Variable with valueReference={start + a} is an output: it cannot be set")
                getattr(owner, attr).reshape(-1)[a:b] = array[pos: pos + b - a]
                pos += b - a
        self._changed(vrs)


class Fmi2Slave(FacadeBase, _Fmi2Slave):
    """The FMI 2 base of a facade: its ports, its log levels and its step results."""

    Ports, STATUS, Experiment = Fmi2Ports, Fmi2Status, DefaultExperiment

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.describe_model()

    @staticmethod
    def step_result(ok, end: float) -> bool:
        """What do_step returns for a step to ``end`` (s): True, or False (pythonfmu answers fmi2Discard;
        the message was logged)."""
        return ok is not False
