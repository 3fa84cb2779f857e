"""Everything that touches fmpy: reading and validating FMUs (and, later, the slave adapter).

This is the only module of the orchestrator that imports fmpy.
"""

from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path

from orchestrator.errors import ScenarioError


@dataclass(frozen=True)
class Variable:
    """What the conformance rules need to know of one FMU variable."""

    name: str
    type: str  # Real, Integer, Boolean, String
    causality: str
    variability: str
    value_reference: int


def model_description(fmu):
    """fmpy's ModelDescription of ``fmu``, read once per file version (wide ports make it slow to parse)."""
    path = Path(fmu)
    if not path.exists():
        raise ScenarioError(f"{path}: no such FMU")
    return _model_description(str(path.resolve()), path.stat().st_mtime_ns)


@lru_cache(maxsize=32)
def _model_description(path, mtime):
    from fmpy import read_model_description

    try:
        return read_model_description(path, validate=False)
    except Exception as exc:  # fmpy raises bare Exceptions for unreadable files
        raise ScenarioError(f"{path}: not a readable FMU ({exc})") from None


def read_variables(fmu) -> list[Variable]:
    """The variables of ``fmu`` (path to a .fmu or an extracted folder)."""
    md = model_description(fmu)
    return [Variable(v.name, v.type, v.causality, v.variability, v.valueReference) for v in md.modelVariables]


def validate(fmu) -> list[str]:
    """fmpy's validation of ``fmu``: a list of problems, empty when it passes."""
    from fmpy.validation import validate_fmu

    path = Path(fmu)
    if not path.exists():
        return [f"{path}: no such FMU"]
    try:
        return [f"{path.name}: {p}" for p in validate_fmu(str(path))]
    except Exception as exc:
        return [f"{path.name}: cannot be validated ({exc})"]


class FmuSlave:
    """An FMI 2 co-simulation FMU behind the slave protocol (instantiate, set up, set/get, step, state).

    Messages the FMU logs are kept; a failing call raises SimulationError carrying them, so a Python
    error inside a unit reaches the user with its own text.

    Args:
        path: the .fmu file. name: instance name. parameters: start values by variable name.
    """

    def __init__(self, path, name: str, parameters: dict | None = None):
        from fmpy import extract
        from fmpy.fmi2 import FMU2Slave

        self.path, self.name = Path(path), name
        if not self.path.is_file():
            raise ScenarioError(f"{self.path}: no such FMU (unit {name})")
        self.md = model_description(self.path)
        self.variables = {v.name: v for v in self.md.modelVariables}
        self.messages: list[str] = []
        self._dir = extract(str(self.path))
        self.fmu = FMU2Slave(guid=self.md.guid, unzipDirectory=self._dir,
                             modelIdentifier=self.md.coSimulation.modelIdentifier, instanceName=name)
        self._callbacks = self._make_callbacks()
        self.fmu.instantiate(callbacks=self._callbacks, loggingOn=True)
        self.parameters = dict(parameters or {})

    def _make_callbacks(self):
        from fmpy.fmi2 import (calloc, fmi2CallbackAllocateMemoryTYPE, fmi2CallbackFreeMemoryTYPE,
                               fmi2CallbackFunctions, fmi2CallbackLoggerTYPE, free)

        def log(component, instance, status, category, message):
            text = message.decode("utf-8", "replace") if isinstance(message, bytes) else str(message)
            self.messages.append(text)

        callbacks = fmi2CallbackFunctions()
        callbacks.logger = fmi2CallbackLoggerTYPE(log)
        callbacks.allocateMemory = fmi2CallbackAllocateMemoryTYPE(calloc)
        callbacks.freeMemory = fmi2CallbackFreeMemoryTYPE(free)
        self._keep = log  # ctypes keeps no reference of its own
        return callbacks

    def _call(self, what, fn, *args):
        try:
            return fn(*args)
        except Exception as exc:
            from orchestrator.errors import SimulationError

            recent = dict.fromkeys(m.splitlines()[0] for m in self.messages[-4:] if m.strip())
            detail = "; ".join(recent) or str(exc)
            raise SimulationError(f"unit {self.name}: {what} failed: {detail}") from None

    @property
    def resources(self) -> Path:
        """The extracted FMU's resources folder."""
        return Path(self._dir) / "resources"

    def vr(self, name):
        try:
            return self.variables[name].valueReference
        except KeyError:
            raise ScenarioError(f"unit {self.name}: no variable {name!r} in {self.path.name}") from None

    def setup(self, start_time=0.0):
        """Set up the experiment, apply the parameters and initialize."""
        self._call("setup", self.fmu.setupExperiment, None, start_time)
        self._call("initialization", self.fmu.enterInitializationMode)
        for name, value in self.parameters.items():
            self.set({name: value})
        self._call("initialization", self.fmu.exitInitializationMode)

    def set(self, values: dict):
        by_type = {}
        for name, value in values.items():
            v = self.variables.get(name) or self.vr(name)
            by_type.setdefault(v.type, ([], []))
            by_type[v.type][0].append(v.valueReference)
            by_type[v.type][1].append(value)
        setters = {"Real": self.fmu.setReal, "Integer": self.fmu.setInteger, "Boolean": self.fmu.setBoolean,
                   "String": self.fmu.setString}
        for vtype, (vrs, vals) in by_type.items():
            if vtype == "String":
                vals = [str(x) for x in vals]  # fmpy encodes them
            self._call(f"setting {vtype} values", setters[vtype], vrs, vals)

    def get(self, names) -> dict:
        getters = {"Real": self.fmu.getReal, "Integer": self.fmu.getInteger, "Boolean": self.fmu.getBoolean}
        out = {}
        for name in names:
            v = self.variables.get(name) or self.vr(name)
            out[name] = self._call(f"reading {name}", getters[v.type], [v.valueReference])[0]
        return out

    def get_values(self, vtype: str, refs: list) -> list:
        getter = {"Real": self.fmu.getReal, "Integer": self.fmu.getInteger, "Boolean": self.fmu.getBoolean}[vtype]
        return self._call("reading outputs", getter, refs)

    def set_values(self, vtype: str, refs: list, values):
        setter = {"Real": self.fmu.setReal, "Integer": self.fmu.setInteger, "Boolean": self.fmu.setBoolean}[vtype]
        self._call("setting inputs", setter, refs, list(values))

    def get_reals(self, vrs):
        return self._call("reading outputs", self.fmu.getReal, vrs)

    def set_reals(self, vrs, values):
        self._call("setting inputs", self.fmu.setReal, vrs, values)

    def do_step(self, t, h):
        self._call(f"step at t = {t:g} s", self.fmu.doStep, t, h)

    def save(self):
        return self._call("saving state", self.fmu.getFMUState)

    def restore(self, state):
        self._call("restoring state", self.fmu.setFMUState, state)

    def terminate(self):
        import shutil

        try:
            self.fmu.terminate()
            self.fmu.freeInstance()
            # unload now, while Python is fully alive: pythonfmu's library tears down Python objects
            self.fmu.freeLibrary()
        finally:
            shutil.rmtree(self._dir, ignore_errors=True)


def read_dependencies(fmu) -> dict:
    """Output name -> names of the inputs it depends on directly (empty: none declared)."""
    md = model_description(fmu)
    out = {}
    for unknown in md.outputs:
        deps = unknown.dependencies
        out[unknown.variable.name] = [] if deps is None else [d.name for d in deps]
    return out
