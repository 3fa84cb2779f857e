"""What every facade shares: the build configuration, array-backed port variables, guarded calls.

Travels inside each FMU (as resources/fmus/facade.py) next to the `models` package.
"""

import json
import traceback
from pathlib import Path

import numpy as np
from pythonfmu import Boolean, Fmi2Causality, Fmi2Slave, Fmi2Variability, Integer, Real, String
from pythonfmu.enums import Fmi2Status

CONFIG_NAME = "build_config.json"
INPUT, OUTPUT, PARAMETER = Fmi2Causality.input, Fmi2Causality.output, Fmi2Causality.parameter
# the tool port's provider outputs, in the order a device takes them (Z row-major first; u last, which
# the device does not take): one block of one array on each side
TOOL_OUTPUTS = (("tool.Z", (3, 3), "impedance at the contact point, N s/m"),
                ("tool.f_eq0", (3,), "equivalent force at t0, N"),
                ("tool.f_eq1", (3,), "equivalent force at t0 + H, N"),
                ("tool.t0", (), "start of the interval the data hold for, s"),
                ("tool.H", (), "length of that interval, s"),
                ("tool.x", (3,), "contact point on the body, m"), ("tool.normal", (3,), "outward unit normal there"),
                ("tool.v", (3,), "body velocity at the contact point, m/s"),
                ("tool.u", (3,), "body displacement at the contact point, m"))
TOOL_SIZE = sum(int(np.prod(shape)) for _, shape, _ in TOOL_OUTPUTS)  # values in TOOL_OUTPUTS


def tool_values_of(tool: dict) -> list:
    """A provider's tool outputs (a ToolPort's dict: Z, f_eq0, f_eq1, t0, H, x, normal, v, u) as the
    floats TOOL_OUTPUTS registers, in its order; written out, as it runs once per interval."""
    flat = np.ravel(tool["Z"]).tolist() + np.ravel(tool["f_eq0"]).tolist() + np.ravel(tool["f_eq1"]).tolist()
    flat += [float(tool["t0"]), float(tool["H"])]
    for key in ("x", "normal", "v", "u"):
        flat += np.ravel(tool[key]).tolist()
    return flat


FILE_PATH = "FilePath"  # declared type of a String parameter that names a file (build.finish_model_description)


def read_config(resources) -> dict:
    """The build configuration shipped in the FMU's resources (or, at build time, next to the script)."""
    path = Path(resources or ".") / CONFIG_NAME
    if not path.is_file():
        path = Path(__file__).resolve().parent / CONFIG_NAME
    return json.loads(path.read_text())


class PortVariables:
    """Registers FMI scalars that read and write numpy arrays held by the facade.

    Names are structured: ``name[i]`` for vectors and ``name[i,j]`` for matrices, indices from 1.
    ``feedthrough`` records, per output name, the input names it depends on directly (for the model
    description's dependencies).

    It also takes over the slave's ``get_real``/``set_real``: pythonfmu calls a getter or setter per
    value, which for a port's vectors (135 to 18,225 values) cost more than the step. Runs of value
    references inside one registered vector or matrix are copied as slices instead; anything else goes
    through its own getter or setter, as pythonfmu would.
    """

    def __init__(self, slave: Fmi2Slave):
        self.slave = slave
        self.feedthrough: dict[str, list[str]] = {}
        self.blocks = []  # (first value reference, size, owner, attribute, causality) of each vector or matrix
        self.parameters = []
        self.ranges: dict[str, tuple] = {}  # parameter name -> (min, max), either None: the model description's
        self.paths: list[str] = []  # String parameters that name files
        self._plans = {}
        slave.get_real, slave.set_real = self.get_real, self.set_real
        for kind in ("integer", "boolean"):  # pythonfmu's own, with the same hooks as Real values
            setattr(slave, f"get_{kind}", self._hooked_get(getattr(type(slave), f"get_{kind}")))
            setattr(slave, f"set_{kind}", self._hooked_set(getattr(type(slave), f"set_{kind}")))

    def _hooked_get(self, get):
        def hooked(vrs):
            self._prepare()
            return get(self.slave, vrs)
        return hooked

    def _hooked_set(self, set_):
        def hooked(vrs, values):
            set_(self.slave, vrs, values)
            self._changed(vrs)
        return hooked

    def _changed(self, vrs):
        hook = getattr(self.slave, "inputs_changed", None)
        if hook is not None:
            hook(vrs)

    def references(self, names) -> set:
        """Value references of the registered variables ``names``."""
        by_name = {v.name: r for r, v in self.slave.vars.items()}
        return {by_name[n] for n in names}

    def _prepare(self):
        hook = getattr(self.slave, "prepare_outputs", None)
        if hook is not None:
            hook()

    def parameter_values(self) -> tuple:
        """The current value of every parameter: a unit built from other values is stale."""
        return tuple(v.getter() for v in self.parameters)

    def _register(self, var, depends_on=None):
        self.slave.register_variable(var, nested=False)
        if var.causality == PARAMETER:
            self.parameters.append(var)
        if var.causality == OUTPUT:
            self.feedthrough[var.name] = list(depends_on or [])

    def vector(self, name, owner, attr, size, causality, depends_on=None, description=None):
        """``owner.attr`` is a numpy vector of ``size``; its entries become ``name[1..size]``."""
        self.fields(owner, attr, [(name, (size,), description)], causality, depends_on)

    def matrix(self, name, owner, attr, rows, cols, causality, depends_on=None, description=None):
        self.blocks.append((len(self.slave.vars), rows * cols, owner, attr, causality))  # row-major, as registered
        for i in range(rows):
            for j in range(cols):
                getter = (lambda i=i, j=j: float(getattr(owner, attr)[i, j]))
                setter = ((lambda v, i=i, j=j: getattr(owner, attr).__setitem__((i, j), v))
                          if causality != OUTPUT else None)
                self._register(Real(f"{name}[{i + 1},{j + 1}]", causality=causality, description=description,
                                    variability=_variability(causality), getter=getter, setter=setter),
                               depends_on)

    def fields(self, owner, attr, specs, causality, depends_on=None) -> dict:
        """Several variables over one flat array ``owner.attr``, as one block: a read or write of the
        ports' values that come together is then one slice, not one per vector. ``specs``: (name,
        shape, description) with shape () for a scalar, (n,) for ``name[1..n]``, (r, c) for
        ``name[i,j]`` (row-major). Returns name -> the field's slice of an input array (a view), for the
        facade to read. An output's ``owner.attr`` may also be a list of floats, or a property that
        builds the values when read."""
        start, offset, views = len(self.slave.vars), 0, {}
        for name, shape, description in specs:
            size = int(np.prod(shape, dtype=int))
            if shape == ():
                names = [name]
            elif len(shape) == 1:
                names = [f"{name}[{i + 1}]" for i in range(size)]
            else:
                names = [f"{name}[{i + 1},{j + 1}]" for i in range(shape[0]) for j in range(shape[1])]
            for k, full in enumerate(names):
                at = offset + k
                getter = (lambda at=at: float(getattr(owner, attr)[at]))
                setter = (lambda v, at=at: getattr(owner, attr).__setitem__(at, v)) if causality != OUTPUT else None
                self._register(Real(full, causality=causality, description=description,
                                    variability=_variability(causality), getter=getter, setter=setter), depends_on)
            if causality != OUTPUT:
                views[name] = getattr(owner, attr)[offset: offset + size].reshape(shape or (1,))
            offset += size
        self.blocks.append((start, offset, owner, attr, causality))
        return views

    def text(self, name, owner, attr, description=None, path=False):
        """A String parameter; ``path``: it names a file (declared type FilePath, which a system description
        gives relative to itself)."""
        self._register(String(name, causality=PARAMETER, variability=Fmi2Variability.fixed, description=description,
                              getter=lambda: getattr(owner, attr), setter=lambda v: setattr(owner, attr, v)))
        if path:
            self.paths.append(name)

    def problems_output(self, check):
        """The String calculated parameter ``parameter_problems``: what ``check()`` (-> list of str) finds
        wrong with the parameters as set, one per line, empty when none. A master reads it in
        initialization mode, before anything is built, to refuse a bad run before t = 0."""
        def text():
            try:
                return "\n".join(check())
            except Exception as exc:  # a check that fails is a problem too, not a crash
                return f"checking the parameters failed: {type(exc).__name__}: {exc}"
        self.slave.register_variable(String("parameter_problems", causality=Fmi2Causality.calculatedParameter,
                                            variability=Fmi2Variability.fixed, getter=text,
                                            description="what is wrong with the parameters, one per line "
                                            "(empty: nothing)"), nested=False)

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

    def _scalar(self, vr):
        var = self.slave.vars[vr]
        if not isinstance(var, Real):
            raise TypeError(f"Variable with valueReference={vr} is not of type Real!")
        return var

    def get_real(self, vrs):
        self._prepare()
        out, block, values = [], None, None
        for k, a, b in self._plan(vrs):
            if k is None:
                out.append(float(self._scalar(a).getter()))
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
                self._scalar(a).setter(values[pos])
                pos += 1
            else:
                start, _, owner, attr, causality = self.blocks[k]
                if causality == OUTPUT:
                    raise TypeError(f"Variable with valueReference={start + a} is an output: it cannot be set")
                getattr(owner, attr).reshape(-1)[a:b] = array[pos: pos + b - a]
                pos += b - a
        self._changed(vrs)

    def scalar(self, name, owner, attr, causality, kind=Real, depends_on=None, description=None, low=None,
               high=None):
        """One variable; ``low``/``high``: a parameter's declared range (FMI min and max, inclusive)."""
        if low is not None or high is not None:
            self.ranges[name] = (low, high)
        getter = lambda: getattr(owner, attr)  # noqa: E731
        setter = (lambda v: setattr(owner, attr, v)) if causality != OUTPUT else None
        var = kind(name, causality=causality, description=description, variability=_variability(causality, kind),
                   getter=getter, setter=setter)
        self._register(var, depends_on)


def _variability(causality, kind=Real):
    if causality == PARAMETER:
        return Fmi2Variability.fixed
    return Fmi2Variability.continuous if kind is Real else Fmi2Variability.discrete


# name, description, declared range (FMI's min and max are inclusive: E = 0 passes them, and the
# unit's own check refuses it)
BODY_PARAMETERS = (("E", "Young's modulus, Pa", 0.0, None), ("nu", "Poisson's ratio", -1.0, 0.5),
                   ("rho", "density, kg/m^3", 0.0, None), ("alpha", "Rayleigh mass coefficient, 1/s", 0.0, None),
                   ("beta", "Rayleigh stiffness coefficient, s", 0.0, None))


def body_parameters(ports: PortVariables, slave, step: float, region_doc: str, regions: int, lowest: int = 0):
    """Register the parameters every mesh unit has: step, region_index (``lowest`` to ``regions`` - 1),
    material and damping."""
    slave.step_size, slave.region_index = step, 0
    slave.E, slave.nu, slave.rho, slave.alpha, slave.beta = 5.0e3, 0.45, 1000.0, 2.0, 1e-3
    ports.scalar("step", slave, "step_size", PARAMETER, description="communication step, s", low=0.0)
    ports.scalar("region_index", slave, "region_index", PARAMETER, kind=Integer, description=region_doc, low=lowest,
                 high=regions - 1)
    for name, doc, low, high in BODY_PARAMETERS:
        ports.scalar(name, slave, name, PARAMETER, description=doc, low=low, high=high)


def body_problems(slave, regions: int, lowest: int = 0) -> list[str]:
    """What is wrong with a mesh unit's step, region_index, material or damping, found without building it."""
    from models.errors import ModelError
    from models.fe import Material, RayleighDamping

    problems = []
    if not slave.step_size > 0:
        problems.append(f"step must be positive, got {slave.step_size} s")
    if not lowest <= slave.region_index < regions:
        problems.append(f"region_index {slave.region_index} does not exist: this body has {regions} regions "
                        f"({lowest} to {regions - 1})")
    for make in (lambda: Material(slave.E, slave.nu, slave.rho), lambda: RayleighDamping(slave.alpha, slave.beta)):
        try:
            make()
        except ModelError as exc:
            problems.append(str(exc))
    return problems


def body_material(slave):
    """(Material, RayleighDamping) from a mesh facade's parameters; raises ModelError when out of range."""
    from models.fe import Material, RayleighDamping

    return Material(slave.E, slave.nu, slave.rho), RayleighDamping(slave.alpha, slave.beta)


def check_step(h: float, step: float):
    if not abs(h - step) <= 1e-9 * abs(step) + 1e-8:  # np.isclose's tolerances, without its cost per step
        raise ValueError(f"communication step {h} s differs from the parameter step = {step} s")


# Inside an FMU the units factor with numpy and scipy only (SuperLU, or the dense inverse where
# SuperLU's factors are dense: models.fe.solvers): with cholespy loaded in FMUs, a process that ran three
# different ones aborted at exit ("corrupted double-linked list") in about 9 runs out of 20, also
# when the factor objects were freed at fmi2Terminate, and again once in two runs on 2026-12-12.
# Those aborts had causes of their own (orchestrator.fmi.free_and_unload, hold_pythonfmu_library):
# with them fixed, cholespy inside the FMUs aborted none of 60 such processes, but the palpation
# loop was no faster (tests/benchmarks/bench_compare.py: 1.02x, 0.98x, 1.01x at 1, 4, 8 kHz).
FMU_FACTORIZATION = "splu-or-inverse"


class Initialization:
    """Outputs that are right already in initialization mode, which other masters read (libcosim moves
    them before the first step). The facade's unit is built from the parameters when an output is first
    read there, and again at exitInitializationMode if a parameter changed since; a build that fails
    during initialization is left for exitInitializationMode to report."""

    unit = None
    _initializing = False
    _built_with = None

    def enter_initialization_mode(self):
        self._initializing = True

    def prepare_outputs(self):
        if self._initializing and self._stale():
            try:
                self._build()
                self._built_with = self.ports.parameter_values()
            except Exception:  # reported, with its message, when initialization ends
                self.unit = None

    def exit_initialization_mode(self):
        self._initializing = False
        if self._stale() and guarded(self, "initialization", self._build) is not False:
            self._built_with = self.ports.parameter_values()

    def _stale(self) -> bool:
        return self.unit is None or self._built_with != self.ports.parameter_values()


class DerivedOutputs:
    """Outputs that follow from the unit's state, each computed on its first read after the state
    changed (``forget_outputs``): most steps nobody reads them, and some cost products with a whole
    mesh (a field, an energy). ``derived(name, compute)``: ``compute()`` gives a dict of one or more
    outputs (values that come together, computed together)."""

    _outputs = None

    def forget_outputs(self):
        self._outputs = {}

    def derived(self, name, compute):
        if self._outputs is None:
            self._outputs = {}
        if name not in self._outputs:
            self._outputs.update(compute())
        return self._outputs[name]


STEP = "step at t = {0:g} s"  # what guarded() says of a failed do_step(t, h), formatted only then


def guarded(slave: Fmi2Slave, what: str, fn, *args):
    """Run ``fn(*args)``; on an exception, log its message and traceback as an FMI error and return False.

    ``what`` names the call in the message; a template such as STEP is formatted with ``args`` only when
    the call fails (a step is guarded thousands of times a second).

    pythonfmu turns an exception into status fatal and drops the log queue, so the user would see only
    "fatal". Logging and returning False instead lets the message reach the master's logger (do_step
    returns fmi2Discard or fmi2Error). A failed initialization is remembered: every later step fails
    with its message.
    """
    failed = getattr(slave, "_failure", None)
    if failed:
        slave.log(failed, Fmi2Status.error)
        return False
    try:
        return fn(*args)
    except Exception as exc:
        what = what.format(*args) if "{" in what else what
        message = f"{slave.instance_name}: {what} failed: {type(exc).__name__}: {exc}"
        slave.log(f"{message}\n{traceback.format_exc()}", Fmi2Status.error)
        slave._failure = message
        return False


__all__ = ["Boolean", "CONFIG_NAME", "DerivedOutputs", "INPUT", "Initialization", "Integer", "OUTPUT", "PARAMETER", "PortVariables", "Real", "STEP",
           "body_material", "body_parameters", "body_problems", "FILE_PATH", "TOOL_OUTPUTS", "TOOL_SIZE", "tool_values_of", "check_step", "guarded", "read_config", "FMU_FACTORIZATION", "np"]
