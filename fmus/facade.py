"""What every facade shares, whichever FMI version it is built for: the build configuration, the
declaration of port quantities (PortVariables; registered by fmus/fmi2.py or fmus/fmi3.py), guarded calls.

Travels inside each FMU (as resources/fmus/facade.py) next to the `models` package.
"""

import json
import traceback
from pathlib import Path

import numpy as np

import ports

CONFIG_NAME = "build_config.json"
# causalities and kinds as the facades name them; each build maps them to its FMI version's
INPUT, OUTPUT, PARAMETER, CALCULATED = "input", "output", "parameter", "calculatedParameter"
# a parameter that may change between steps (FMI: causality parameter, variability tunable), which a
# description need not connect: the device's operator.target, set by whoever drives the hand
TUNABLE = "tunable"
Real, Integer, Boolean = "Real", "Integer", "Boolean"


def fmi_causality(causality: str) -> str:
    """The FMI causality of a facade's causality (a tunable one is a parameter)."""
    return PARAMETER if causality == TUNABLE else causality

TOOL_OUTPUTS = ports.TOOL_OUTPUTS  # the tool port's provider outputs, in the order a device takes them
TOOL_SIZE = sum(int(np.prod(shape)) for _, shape, _ in TOOL_OUTPUTS)  # values in TOOL_OUTPUTS


def tool_values_of(tool: dict) -> list:
    """A provider's tool outputs (a ToolPort's dict: Z, f_eq0, f_eq1, t0, H, x, normal, v, u) as the
    floats TOOL_OUTPUTS registers, in its order; written out, as it runs once per interval."""
    flat = np.ravel(tool[ports.Z]).tolist() + np.ravel(tool[ports.F_EQ0]).tolist() + np.ravel(tool[ports.F_EQ1]).tolist()
    flat += [float(tool[ports.T0]), float(tool[ports.H])]
    for key in (ports.X, ports.NORMAL, ports.V, ports.U):
        flat += np.ravel(tool[key]).tolist()
    return flat


FILE_PATH = ports.FILE_PATH  # declared type of a String parameter that names a file (build.finish_model_description)


def read_config(resources) -> dict:
    """The build configuration shipped in the FMU's resources (or, at build time, next to the script)."""
    path = Path(resources or ".") / CONFIG_NAME
    if not path.is_file():
        path = Path(__file__).resolve().parent / CONFIG_NAME
    return json.loads(path.read_text())


class PortVariables:
    """Declares a facade's variables once, for either FMI build (fmus/fmi2.py, fmus/fmi3.py).

    A facade names each port quantity with its shape: ``fields(owner, attr, [(name, shape, doc)])`` puts
    several over one flat array ``owner.attr``; ``vector``, ``matrix`` and ``scalar`` declare one each.
    The FMI 3 build registers one variable per quantity (an array with its dimensions); the FMI 2 build
    registers its entries as scalars ``name[i]`` and ``name[i,j]`` (indices from 1, row-major).
    ``depends_on`` and ``references`` take quantity names in both.

    Kept for the build: ``feedthrough`` (output quantity -> the input quantities it depends on
    directly), ``ranges`` (parameter -> declared (min, max), either None), ``paths`` (String parameters
    that name a file), ``shapes`` (quantity -> shape, () for a scalar).
    """

    def __init__(self, slave):
        self.slave = slave
        self.feedthrough: dict[str, list[str]] = {}
        self.ranges: dict[str, tuple] = {}
        self.paths: list[str] = []
        self.shapes: dict[str, tuple] = {}
        self._refs: dict[str, list[int]] = {}  # quantity -> its value references
        self._set: set[int] = set()  # the value references a master has set (``was_set``)
        self._output_refs: set[int] = set()  # the outputs' value references: reading one prepares the outputs
        self._parameters = []  # (owner, attr, offset, size) of every parameter; size None: a scalar

    # --- what a build provides: its variable classes and enums, and how it lays out ``fields`` ------
    KINDS: dict = {}  # "Real", "Integer", "Boolean" -> the build's variable class
    # one variable per quantity (FMI 3); quantities of n x n entries that only a pipelined port needs are
    # declared in that build alone (FMI 2's model description would grow by two Z's worth of scalars)
    ARRAYS = False
    STRING = None  # its String class
    CAUSALITY = None  # its causality enum
    VARIABILITY = None  # its variability enum

    def _fields(self, owner, attr, specs, causality) -> dict:
        """Register ``specs`` over the flat array ``owner.attr``; returns name -> value references."""
        raise NotImplementedError

    def _variability(self, causality, kind="Real"):
        if causality == TUNABLE:
            return self.VARIABILITY.tunable
        if causality in (PARAMETER, CALCULATED):
            return self.VARIABILITY.fixed
        return self.VARIABILITY.continuous if kind == "Real" else self.VARIABILITY.discrete

    def _register(self, var) -> int:
        self.slave.register_variable(var, nested=False)
        return var.value_reference

    def _scalar(self, name, getter, setter, causality, kind, description) -> int:
        """Register one Real, Integer or Boolean; returns its value reference."""
        return self._register(self.KINDS[kind](name, causality=getattr(self.CAUSALITY, causality),
                                               description=description, getter=getter, setter=setter,
                                               variability=self._variability(causality, kind)))

    def _string(self, name, getter, setter, causality, description) -> int:
        return self._register(self.STRING(name, causality=getattr(self.CAUSALITY, causality), getter=getter,
                                          variability=self.VARIABILITY.fixed, description=description, setter=setter))

    def _hooked_get(self, get):
        """The slave's ``get`` (an unbound getter of its FMI base), with ``prepare_outputs`` run first when an
        output is among the references read."""
        def hooked(vrs):
            self._prepare(vrs)
            return get(self.slave, vrs)
        return hooked

    def _hooked_set(self, set_):
        """The slave's ``set_``, with ``inputs_changed`` told after."""
        def hooked(vrs, values):
            set_(self.slave, vrs, values)
            self._changed(vrs)
        return hooked

    def _prepare(self, vrs):
        """``prepare_outputs`` before a read of ``vrs``, when an output is among them (a parameter's read, even
        a calculated one, builds nothing)."""
        if self._output_refs.isdisjoint(vrs):
            return
        hook = getattr(self.slave, "prepare_outputs", None)
        if hook is not None:
            hook()

    def _changed(self, vrs):
        self._set.update(vrs)
        hook = getattr(self.slave, "inputs_changed", None)
        if hook is not None:
            hook(vrs)

    # --- what facades call -------------------------------------------------------------------------
    def _declared(self, name, shape, causality, depends_on, refs):
        self.shapes[name], self._refs[name] = tuple(shape), list(refs)
        if causality == OUTPUT:
            self._output_refs.update(refs)
            self.feedthrough[name] = list(depends_on or [])

    def fields(self, owner, attr, specs, causality, depends_on=None) -> dict:
        """Several quantities over one flat array ``owner.attr``: values that move together are one
        slice. ``specs``: (name, shape, description), shape () for a scalar. Returns name -> the
        quantity's part of an input's array (a view, shaped), for the facade to read. An output's
        ``owner.attr`` may also be a list of floats, or a property that builds the values when read."""
        refs = self._fields(owner, attr, specs, causality)
        views, offset = {}, 0
        for name, shape, _ in specs:
            size = int(np.prod(shape, dtype=int))
            self._declared(name, shape, causality, depends_on, refs[name])
            if causality != OUTPUT:
                views[name] = getattr(owner, attr)[offset: offset + size].reshape(shape or (1,))
            if causality == PARAMETER:
                self._parameters.append((owner, attr, offset, size))
            offset += size
        return views

    def vector(self, name, owner, attr, size, causality, depends_on=None, description=None):
        """``owner.attr`` is a numpy vector of ``size`` (an output's may be a property giving one)."""
        self.fields(owner, attr, [(name, (size,), description)], causality, depends_on)

    def matrix(self, name, owner, attr, rows, cols, causality, depends_on=None, description=None):
        """``owner.attr`` is a numpy array of ``rows`` x ``cols`` (row-major)."""
        self.fields(owner, attr, [(name, (rows, cols), description)], causality, depends_on)

    def scalar(self, name, owner, attr, causality, kind=Real, depends_on=None, description=None, low=None,
               high=None):
        """One variable ``owner.attr``; ``low``/``high``: a parameter's declared range (FMI min and max,
        inclusive)."""
        if low is not None or high is not None:
            self.ranges[name] = (low, high)
        getter = lambda: getattr(owner, attr)  # noqa: E731
        setter = (lambda v: setattr(owner, attr, v)) if causality != OUTPUT else None
        ref = self._scalar(name, getter, setter, causality, kind, description)
        self._declared(name, (), causality, depends_on, [ref])
        if causality == PARAMETER:
            self._parameters.append((owner, attr, 0, None))

    def text(self, name, owner, attr, description=None, path=False):
        """A String parameter; ``path``: it names a file (declared type FilePath, which a system
        description gives relative to itself)."""
        ref = self._string(name, lambda: getattr(owner, attr), lambda v: setattr(owner, attr, v), PARAMETER,
                           description)
        self._declared(name, (), PARAMETER, None, [ref])
        self._parameters.append((owner, attr, 0, None))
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
        ref = self._string("parameter_problems", text, None, CALCULATED,
                           "what is wrong with the parameters, one per line (empty: nothing)")
        self._declared("parameter_problems", (), CALCULATED, None, [ref])

    def was_set(self, name) -> bool:
        """Whether a master has ever set (an entry of) the input quantity ``name``: an optional input
        (ports.OPTIONAL_INPUTS) that nothing is connected to never is."""
        return not self._set.isdisjoint(self._refs[name])

    def references(self, names) -> set:
        """Value references of the quantities ``names`` (every entry of each)."""
        return {r for n in names for r in self._refs[n]}

    def parameter_values(self) -> tuple:
        """The current value of every parameter (copies): a unit built from other values is stale."""
        out = []
        for owner, attr, offset, size in self._parameters:
            value = getattr(owner, attr)
            out.append(value if size is None else np.ravel(value)[offset: offset + size].tolist())
        return tuple(out)


def shaped_names(name: str, shape: tuple) -> list[str]:
    """The FMI 2 names of a quantity's entries: ``name`` for a scalar, ``name[i]``, ``name[i,j]`` (from 1,
    row-major)."""
    if shape == ():
        return [name]
    return [name + "[" + ",".join(str(i + 1) for i in index) + "]" for index in np.ndindex(*shape)]


# name, description, declared range (FMI's min and max are inclusive: E = 0 passes them, and the
# unit's own check refuses it)
BODY_PARAMETERS = (("E", "Young's modulus, Pa", 0.0, None), ("nu", "Poisson's ratio", -1.0, 0.5),
                   ("rho", "density, kg/m^3", 0.0, None), ("alpha", "Rayleigh mass coefficient, 1/s", 0.0, None),
                   ("beta", "Rayleigh stiffness coefficient, s", 0.0, None))


PREPARE = ("all", "on_switch")  # when a mesh unit builds its regions' matrices: at set-up, or at each's first switch


def body_parameters(ports: PortVariables, slave, step: float, region_doc: str, regions: int, lowest: int = 0):
    """Register the parameters every mesh unit has: step, region_index (``lowest`` to ``regions`` - 1),
    material and damping."""
    slave.step_size, slave.region_index = step, 0
    slave.E, slave.nu, slave.rho, slave.alpha, slave.beta = 5.0e3, 0.45, 1000.0, 2.0, 1e-3
    slave.prepare = "all"
    ports.scalar("step", slave, "step_size", PARAMETER, description="communication step, s", low=0.0)
    ports.text("prepare", slave, "prepare", description="all: every region's matrices and factors at set-up (no "
               "pause at a switch); on_switch: a region's at its first switch (a quick set-up, a pause there)")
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
    if slave.prepare not in PREPARE:
        problems.append(f"prepare must be one of {', '.join(PREPARE)}, got {slave.prepare!r}")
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
# when the factor objects were freed at fmi2Terminate.
# Those aborts had causes of their own (orchestrator.fmi.free_and_unload, hold_pythonfmu_library):
# with them fixed, cholespy inside the FMUs aborted none of 60 such processes, but the palpation
# loop was no faster (tests/benchmarks/bench_compare.py: 1.02x, 0.98x, 1.01x at 1, 4, 8 kHz). So the
# FMUs take cholespy only for matrices of more than models.fe.solvers.LARGE_ROWS rows (a large body's
# coarse mesh), where its solves are twice as fast as SuperLU's ("sized").
FMU_FACTORIZATION = "sized"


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


class FacadeBase:
    """What the FMI 3 and FMI 2 bases (fmus/fmi3.py, fmus/fmi2.py) do alike for a facade: its name,
    description and default experiment (``experiment``: start, stop, step, s) in the model
    description, and its log levels. ``STATUS``: the build's status enum; ``Experiment``: its class."""

    experiment = (0.0, 1.0, 1e-3)
    STATUS = None
    Experiment = None

    def describe_model(self):
        cls = type(self)
        self.author, self.description = "norton-cosim", getattr(cls, "description", None)
        start, stop, step = cls.experiment
        self.default_experiment = self.Experiment(start_time=start, stop_time=stop, step_size=step)

    def log_error(self, message: str):
        self.log(message, self.STATUS.error)

    def log_warning(self, message: str):
        self.log(message, self.STATUS.warning)


STEP = "step at t = {0:g} s"  # what guarded() says of a failed do_step(t, h), formatted only then


def guarded(slave, what: str, fn, *args):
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
        slave.log_error(failed)
        return False
    try:
        return fn(*args)
    except Exception as exc:
        what = what.format(*args) if "{" in what else what
        message = f"{slave.instance_name}: {what} failed: {type(exc).__name__}: {exc}"
        slave.log_error(f"{message}\n{traceback.format_exc()}")
        slave._failure = message
        return False


# the names facades import from here (fmus/*_fmu.py, child_facade.py)
__all__ = ["Boolean", "CALCULATED", "CONFIG_NAME", "DerivedOutputs", "FacadeBase", "FILE_PATH", "FMU_FACTORIZATION",
           "INPUT", "Initialization", "Integer", "OUTPUT", "PARAMETER", "PortVariables", "Real", "STEP", "TOOL_OUTPUTS",
           "TOOL_SIZE", "TUNABLE", "body_material", "body_parameters", "body_problems", "check_step", "guarded", "read_config",
           "shaped_names", "tool_values_of"]
