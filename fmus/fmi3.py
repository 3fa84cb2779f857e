"""The FMI 3 build of a facade (pythonfmu3): each port quantity is one variable, an array with its
dimensions (DESIGN: "Port variables in FMI 3").

``Fmi3Slave`` is the base a facade is joined with for an FMI 3 FMU (fmus/build.py writes the script:
``class FineMesh(FineMeshFacade, Fmi3Slave)``); its ports are ``Fmi3Ports``. Travels inside FMI 3 FMUs.
"""

import numpy as np
from pythonfmu3 import Boolean, DefaultExperiment, Dimension, Fmi3Causality, Fmi3Status, Fmi3Variability, Float64
from pythonfmu3 import Fmi3Slave as _Fmi3Slave
from pythonfmu3 import Int64, String
from pythonfmu3.fmi3slave import Fmi3StepResult

from fmus.facade import OUTPUT, FacadeBase, PortVariables, fmi_causality

FMI_VERSION = 3


class Fmi3Ports(PortVariables):
    """Registers each quantity as one FMI 3 variable over the facade's arrays: a port's impedance is one
    Float64 of dimensions [n, n], moved by one get or set.

    The slave's gets run ``prepare_outputs`` first and its sets ``inputs_changed`` after, as in the FMI 2
    build. pythonfmu3 calls one getter or setter per variable; a list of Float64 references that runs
    through one ``fields`` block in order (the device's eight tool inputs) is read or written as one
    slice instead (set: 12.7 against 7.7 us for FMI 2's 26 scalars before; see docs/performance.md).
    """

    KINDS, STRING = {"Real": Float64, "Integer": Int64, "Boolean": Boolean}, String
    ARRAYS = True
    CAUSALITY, VARIABILITY = Fmi3Causality, Fmi3Variability

    def __init__(self, slave):
        super().__init__(slave)
        self.blocks = []  # (owner, attribute, causality) of each fields call
        self._where = {}  # Float64 value reference -> (block, first entry, end)
        self._plans = {}
        for kind in ("int64", "boolean"):  # (not String: parameter_problems must not build the unit)
            setattr(slave, f"get_{kind}", self._hooked_get(getattr(_Fmi3Slave, f"get_{kind}")))
            setattr(slave, f"set_{kind}", self._hooked_set(getattr(_Fmi3Slave, f"set_{kind}")))
        slave.get_float64, slave.set_float64 = self.get_float64, self.set_float64
        self._get64, self._set64 = (lambda vrs: _Fmi3Slave.get_float64(slave, vrs),
                                    lambda vrs, values: _Fmi3Slave.set_float64(slave, vrs, values))

    def _plan(self, vrs):
        """(block, first entry, end) when ``vrs`` run through one block in order, else None."""
        key = tuple(vrs)
        if key not in self._plans:
            where = [self._where.get(r) for r in key]
            whole = None
            if where and all(where) and len({w[0] for w in where}) == 1 and all(
                    a[2] == b[1] for a, b in zip(where, where[1:])):
                whole = (where[0][0], where[0][1], where[-1][2])
            self._plans[key] = whole
        return self._plans[key]

    def get_float64(self, vrs):
        self._prepare(vrs)
        plan = self._plan(vrs)
        if plan is None:
            return self._get64(vrs)
        owner, attr, _ = self.blocks[plan[0]]
        return _slice(getattr(owner, attr), plan[1], plan[2])

    def set_float64(self, vrs, values):
        plan = self._plan(vrs)
        if plan is None:
            self._set64(vrs, values)
        else:
            owner, attr, causality = self.blocks[plan[0]]
            if causality == OUTPUT:
                raise TypeError(f"Variable with valueReference={vrs[0]} is an output: it cannot be set")
            getattr(owner, attr).reshape(-1)[plan[1]: plan[2]] = values
        self._changed(vrs)

    @property
    def array_starts(self) -> dict:
        """Name -> start values of every array input and parameter (the build writes them whole)."""
        return {v.name: v.getter() for v in self.slave.vars.values() if getattr(v, "dimensions", None)
                and v.causality in (Fmi3Causality.input, Fmi3Causality.parameter)}

    def _fields(self, owner, attr, specs, causality) -> dict:
        offset, refs = 0, {}
        self.blocks.append((owner, attr, causality))
        for name, shape, description in specs:
            size = int(np.prod(shape, dtype=int))
            a, b = offset, offset + size
            if shape == ():
                getter = (lambda a=a: float(getattr(owner, attr)[a]))
                setter = (lambda v, a=a: getattr(owner, attr).__setitem__(a, v)) if causality != OUTPUT else None
            else:
                getter = (lambda a=a, b=b: _slice(getattr(owner, attr), a, b))
                setter = ((lambda v, a=a, b=b: getattr(owner, attr).reshape(-1).__setitem__(slice(a, b), v))
                          if causality != OUTPUT else None)
            dims = [Dimension(start=str(d)) for d in shape]
            fmi = getattr(Fmi3Causality, fmi_causality(causality))
            refs[name] = [self._register(Float64(name, causality=fmi, getter=getter,
                                                 description=description, variability=self._variability(causality),
                                                 dimensions=dims, setter=setter))]
            self._where[refs[name][0]] = (len(self.blocks) - 1, a, b)
            offset = b
        return refs


def _slice(values, a, b) -> list:
    """Entries a to b of an array or list of floats, as floats."""
    return values[a:b] if type(values) is list else np.ravel(values)[a:b].tolist()


_STEPPED, _FAILED = Fmi3StepResult(), Fmi3StepResult(status=Fmi3Status.error)  # made once: a step is 5 us


class Fmi3Slave(FacadeBase, _Fmi3Slave):
    """The FMI 3 base of a facade: its ports, its log levels, its step results and the independent
    variable ``time`` FMI 3 asks for."""

    Ports, STATUS, Experiment = Fmi3Ports, Fmi3Status, DefaultExperiment

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.describe_model()
        self.fmi_time = 0.0
        self.register_variable(Float64("time", causality=Fmi3Causality.independent,
                                       variability=Fmi3Variability.continuous, description="simulation time, s",
                                       getter=lambda: self.fmi_time), nested=False)

    def step_result(self, ok, end: float) -> Fmi3StepResult:
        """What do_step returns for a step to ``end`` (s): ok, or fmi3Error (the message was logged)."""
        self.fmi_time = end
        return _STEPPED if ok is not False else _FAILED
