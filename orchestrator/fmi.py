"""Everything that touches fmpy: reading and validating FMUs, and the slave adapter (FMI 2 and FMI 3).

This is the only module of the orchestrator that imports fmpy.
"""

import math
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path

from orchestrator.errors import ScenarioError
from orchestrator.system import flat_values


@dataclass(frozen=True)
class Variable:
    """What the conformance rules need to know of one FMU variable."""

    name: str
    type: str  # Real, Integer, Boolean, String
    causality: str
    variability: str
    value_reference: int
    low: float | None = None  # declared min and max (FMI: inclusive), when the model description gives them
    high: float | None = None
    declared_type: str | None = None  # e.g. FilePath: a String that names a file
    start: str | None = None  # the start value as the model description writes it
    unit: str | None = None  # its unit: the model description's, or the end of its description ("..., N")
    shape: tuple = ()  # an FMI 3 array's dimensions (row-major); () for a scalar
    native: str | None = None  # the model description's own type name (FMI 3: Float32, UInt8, Binary, ...)

    @property
    def size(self) -> int:
        """How many values it holds: 1 for a scalar."""
        return math.prod(self.shape)


def _bound(text):
    try:
        return None if text is None else float(text)
    except ValueError:
        return None


def model_description(fmu):
    """fmpy's ModelDescription of ``fmu``, read once per file version (wide ports make it slow to parse)."""
    path = Path(fmu)
    if not path.exists():
        raise ScenarioError(f"{path}: no such FMU")
    return _model_description(str(path.resolve()), path.stat().st_mtime_ns)


def _unsafe_names(path) -> list[str]:
    """Members of the FMU archive that would land outside its folder when extracted."""
    import zipfile

    if not zipfile.is_zipfile(path):
        return []  # an extracted folder, or not a zip (reported when read)
    with zipfile.ZipFile(path) as z:
        names = z.namelist()
    return [n for n in names if n.startswith(("/", "\\")) or ":" in n.split("/")[0]
            or ".." in n.replace("\\", "/").split("/")]


@lru_cache(maxsize=32)
def _model_description(path, mtime):
    from fmpy import read_model_description

    unsafe = _unsafe_names(path)
    if unsafe:
        raise ScenarioError(f"{path}: refused: the archive holds an unsafe path {unsafe[0]!r} (absolute or with ../)")
    try:
        return read_model_description(path, validate=False)
    except Exception as exc:  # fmpy raises bare Exceptions for unreadable files
        raise ScenarioError(f"{path}: not a readable FMU ({exc})") from None


def binary_problem(fmu) -> str | None:
    """Why ``fmu`` cannot run on this machine (no co-simulation binary for this platform), or None."""
    import zipfile

    from fmpy import platform, sharedLibraryExtension

    md = model_description(fmu)
    if md.coSimulation is None:
        return f"{fmu}: not a co-simulation FMU"
    if not zipfile.is_zipfile(fmu):
        return None
    with zipfile.ZipFile(fmu) as z:
        names = z.namelist()
    folder = "binaries/" + (platform if md.fmiVersion.startswith("2") else _fmi3_platform())
    if f"{folder}/{md.coSimulation.modelIdentifier}{sharedLibraryExtension}" in names:
        return None
    has = sorted({n.split("/")[1] for n in names if n.startswith("binaries/") and n.count("/") >= 2})
    return f"{fmu}: no binary for {folder.split('/')[1]} (has: {', '.join(has) or 'none'})"


def unsupported(fmu) -> str | None:
    """What of ``fmu`` this master cannot run (FMI 3 clocks, scheduled execution), or None."""
    md = model_description(fmu)
    clocks = [v.name for v in md.modelVariables if v.type == "Clock"]
    if clocks:
        return (f"{Path(fmu).name} has clocks ({', '.join(clocks[:3])}{', ...' if len(clocks) > 3 else ''}): "
                "FMI 3 clocked co-simulation is not supported by this master")
    if md.coSimulation is None and md.scheduledExecution is not None:
        return f"{Path(fmu).name} offers only scheduled execution, which this master does not support"
    return None


def _fmi3_platform() -> str:
    from fmpy import platform_tuple

    return platform_tuple


def read_variables(fmu) -> list[Variable]:
    """The variables of ``fmu`` (path to a .fmu or an extracted folder)."""
    md = model_description(fmu)
    by_vr = {v.valueReference: v for v in md.modelVariables}
    return [Variable(v.name, kind(v.type), v.causality, v.variability, v.valueReference, _bound(v.min), _bound(v.max),
                     getattr(v.declaredType, "name", None), v.start, unit_of(v), shape_of(v, by_vr), v.type)
            for v in md.modelVariables]


def shape_of(v, by_vr: dict) -> tuple:
    """An FMI 3 variable's dimensions: each a fixed start, or a structural parameter's start value."""
    shape = []
    for d in getattr(v, "dimensions", None) or []:
        if d.start is not None:
            shape.append(int(d.start))
            continue
        ref = by_vr.get(d.valueReference) if d.variable is None else d.variable
        try:
            shape.append(int(ref.start))
        except (AttributeError, TypeError, ValueError):
            raise ScenarioError(f"{v.name}: a dimension of this array names no structural parameter with a start "
                                "value") from None
    return tuple(shape)


def unit_of(v) -> str | None:
    """A model variable's unit: its declared unit, else what its description ends with after a comma
    when that reads as a unit ("force on the operator, N" -> "N")."""
    import re

    declared = v.unit or getattr(v.declaredType, "unit", None)
    if declared:
        return declared
    m = re.search(r",\s*([A-Za-z0-9/^*]+(?: [A-Za-z0-9/^*]+)?)\s*$", v.description or "")
    return m[1] if m and len(m[1]) <= 8 else None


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


KINDS = {"Float64": "Real", "Float32": "Real", "Boolean": "Boolean", "String": "String", "Enumeration": "Integer",
         "Binary": "Binary", **{f"{u}Int{b}": "Integer" for u in ("", "U") for b in (8, 16, 32, 64)}}
# FMI 3 passes an Enumeration as an Int64 (fmi3GetInt64 / fmi3SetInt64; fmpy has no get/setEnumeration)
CALLS = {"Enumeration": "Int64"}


def kind(native: str) -> str:
    """The FMI 2 type name (Real, Integer, Boolean, String) of an FMI 2 or FMI 3 variable type."""
    return KINDS.get(native, native)


class FmuSlave:
    """An FMI 2 or FMI 3 co-simulation FMU behind the slave protocol (set up, set/get, step, state).

    Values are exchanged by the FMI 2 type names (Real, Integer, Boolean); FMI 3's Float32/Float64,
    the integer types and Boolean map onto them. Messages the FMU logs are kept; a failing call raises
    SimulationError carrying them, so a Python error inside a unit reaches the user with its own text.

    Args:
        path: the .fmu file. name: instance name. parameters: start values by variable name.
    """

    def __init__(self, path, name: str, parameters: dict | None = None):
        from fmpy import extract

        self.path, self.name = Path(path), name
        if not self.path.is_file():
            raise ScenarioError(f"{self.path}: no such FMU (unit {name})")
        self.md = model_description(self.path)
        if self.md.coSimulation is None:
            raise ScenarioError(f"{self.path}: unit {name} is not a co-simulation FMU")
        self.fmi3 = self.md.fmiVersion.startswith("3")
        self.variables = {v.name: v for v in self.md.modelVariables}
        self.messages: list[str] = []
        self.warnings: list[str] = []  # what the FMU logged with status warning, each once
        self.errors_logged = 0  # messages logged with status error or worse
        self.parameters = dict(parameters or {})
        self.failed = False  # a call has failed: the instance may only be freed
        self.fatal = False  # a call returned fmi2Fatal / fmi3Fatal: the instance may not even be freed
        self._dir = extract(str(self.path))
        self._gil_kept = None  # the library as a ctypes.PyDLL (_function), made on first use
        self._python_unit = hold_pythonfmu_library(library_path(self._dir, self.md))
        args = dict(guid=self.md.guid, unzipDirectory=self._dir, modelIdentifier=self.md.coSimulation.modelIdentifier,
                    instanceName=name)
        if self.fmi3:
            from fmpy.fmi3 import FMU3Slave

            self.fmu = FMU3Slave(**args)
            self._keep = self._fmi3_logger()
            self._call("instantiation", self.fmu.instantiate, False, True, False, False, self._keep)
            self.do_step = self._fmi3_do_step(self._function("fmi3DoStep"), self.fmu.component)
            self._native = {v.valueReference: v.type for v in self.md.modelVariables}  # FMI 3 type names
            by_vr = {v.valueReference: v for v in self.md.modelVariables}
            self._sizes = {v.valueReference: math.prod(shape_of(v, by_vr)) for v in self.md.modelVariables
                           if getattr(v, "dimensions", None)}
        else:
            from fmpy.fmi2 import FMU2Slave

            self.fmu = FMU2Slave(**args)
            self._call("instantiation", self.fmu.instantiate, False, self._fmi2_callbacks(), True)
            self.do_step = self._fmi2_do_step(self._function("fmi2DoStep"), self.fmu.component)
            self._sizes = {}
        self._buffers = {}
        self._mode = "instantiated"  # then "initializing" (configure), "stepping" (setup)

    def _keep_message(self, message, status=0):
        text = _text(message)
        self.messages.append(text)
        if status == WARNING and text not in self.warnings:  # said once each: the run prints them at the end
            self.warnings.append(text)
        if status >= ERROR:
            self.errors_logged += 1

    def _fmi2_callbacks(self):
        from fmpy.fmi2 import (calloc, fmi2CallbackAllocateMemoryTYPE, fmi2CallbackFreeMemoryTYPE,
                               fmi2CallbackFunctions, fmi2CallbackLoggerTYPE, free)

        def log(component, instance, status, category, message):
            self._keep_message(message, status)

        callbacks = fmi2CallbackFunctions()
        callbacks.logger = fmi2CallbackLoggerTYPE(log)
        callbacks.allocateMemory = fmi2CallbackAllocateMemoryTYPE(calloc)
        callbacks.freeMemory = fmi2CallbackFreeMemoryTYPE(free)
        self._keep = log  # ctypes keeps no reference of its own
        return callbacks

    def _fmi3_logger(self):
        def log(environment, status, category, message):
            self._keep_message(message, status)

        return log

    def _call(self, what, fn, *args):
        try:
            return fn(*args)
        except Exception as exc:
            from orchestrator.errors import SimulationError

            self.failed = True
            self.fatal = self.fatal or getattr(exc, "status", None) == FATAL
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

    def _variable(self, name):
        v = self.variables.get(name)
        if v is None:
            self.vr(name)  # raises, naming the variable
        return v

    def configure(self, start_time=0.0):
        """Set up the experiment, enter initialization mode and apply the parameters: nothing is built
        yet, so ``parameter_problems`` can be read cheaply. Done once; ``setup`` calls it if needed."""
        if self._mode != "instantiated":
            return
        if self.fmi3:
            self._call("initialization", self.fmu.enterInitializationMode, None, start_time)
        else:
            self._call("setup", self.fmu.setupExperiment, None, start_time)
            self._call("initialization", self.fmu.enterInitializationMode)
        self._mode = "initializing"
        for name, value in self.parameters.items():
            self.set({name: value})

    def parameter_problems(self) -> list[str]:
        """What the unit finds wrong with its parameters, once configured: the lines of its String
        calculated parameter ``parameter_problems`` (our units declare one; any other FMU: none)."""
        v = self.variables.get("parameter_problems")
        if v is None or v.type != "String" or v.causality != "calculatedParameter":
            return []
        text = self.get_values("String", [v.valueReference])[0]  # text (get_values decodes)
        return [line for line in text.splitlines() if line.strip()]

    def setup(self, start_time=0.0):
        """Set up the experiment, apply the parameters and initialize."""
        self.configure(start_time)
        self._call("initialization", self.fmu.exitInitializationMode)
        self._mode = "stepping"

    def set(self, values: dict):
        """Set variables by name. An array takes a list (nested lists for a matrix, row-major); an FMI 2
        vector given by its base name (``mass`` for mass[1..3]) takes a list too."""
        by_type = {}
        for name, value in values.items():
            for v, x in self._assignments(name, value):
                refs, vals = by_type.setdefault(kind(v.type), ([], []))
                refs.append(v.valueReference)
                vals.extend(x)
        for vtype, (refs, vals) in by_type.items():
            self.set_values(vtype, refs, vals)

    def _assignments(self, name, value) -> list:
        """(model variable, its values as a flat list) for ``value`` given to ``name``."""
        v = self.variables.get(name)
        if v is None and isinstance(value, (list, tuple)):
            entries = sorted((n for n in self.variables if n.startswith(name + "[") and n.endswith("]")),
                             key=lambda n: tuple(int(i) for i in n[len(name) + 1:-1].split(",")))
            flat = flat_values(value)
            if entries and len(entries) == len(flat):
                return [(self.variables[n], [x]) for n, x in zip(entries, flat)]
        v = self._variable(name)
        flat = flat_values(value) if isinstance(value, (list, tuple)) else [value]
        if kind(v.type) == "String":
            flat = [str(x) for x in flat]  # fmpy encodes strings
        elif kind(v.type) == "Binary":
            flat = [binary_value(x) for x in flat]
        return [(v, flat)]

    def get(self, names) -> dict:
        """Values by name: a scalar's value, an array's values as a flat list (row-major)."""
        out = {}
        for name in names:
            v = self._variable(name)
            got = self.get_values(kind(v.type), [v.valueReference])
            out[name] = got if getattr(v, "dimensions", None) else got[0]
        return out

    def count(self, refs) -> int:
        """How many values ``refs`` hold (an FMI 3 array holds several)."""
        sizes = self._sizes
        return sum(sizes.get(r, 1) for r in refs) if sizes else len(refs)

    def _natives(self, refs):
        """Groups of (native type, positions) when FMI 3 refs of one kind have several native types."""
        groups = {}
        for i, r in enumerate(refs):
            groups.setdefault(self._native[r], []).append(i)
        return groups

    def _prepared(self, op: str, vtype: str, refs) -> tuple:
        """(function, value references, count, values buffer) for FMI 2 get/set of ``refs``, built once
        per distinct list: fmpy's wrappers build both ctypes arrays on every call."""
        key = (op, vtype, tuple(refs))
        hit = self._buffers.get(key)
        if hit is None:
            from fmpy.fmi2 import fmi2Boolean, fmi2Integer, fmi2Real, fmi2ValueReference

            ctype = {"Real": fmi2Real, "Integer": fmi2Integer, "Boolean": fmi2Boolean}[vtype]
            fn = self._function(f"fmi2{op}{vtype}")
            hit = self._buffers[key] = (fn, (fmi2ValueReference * len(refs))(*refs), len(refs), (ctype * len(refs))())
        return hit

    def _prepared3(self, op: str, refs) -> tuple | None:
        """(function, value references, count of refs, values buffer, count of values) for an FMI 3 get
        or set of numeric or Boolean ``refs`` of one native type, built once per distinct list; None for
        any other (String, Binary, mixed types: those go through fmpy's own calls)."""
        key = (op, tuple(refs))
        if key not in self._buffers:
            natives = {self._native[r] for r in refs}
            native = natives.pop() if len(natives) == 1 else None
            native = CALLS.get(native, native)
            if native is None or native in ("String", "Binary"):
                self._buffers[key] = None
            else:
                from fmpy import fmi3

                n = self.count(refs)
                fn = self._function(f"fmi3{op}{native}")
                self._buffers[key] = (fn, (fmi3.fmi3ValueReference * len(refs))(*refs), len(refs),
                                      (getattr(fmi3, f"fmi3{native}") * n)(), n)
        return self._buffers[key]

    def _function(self, name: str):
        """The library's FMI function ``name`` (FMI 2 or 3), for the calls the master repeats (gets, sets,
        steps).

        A unit built by pythonfmu runs Python in every call and takes the GIL for all of it, so its
        calls go through a PyDLL view of the same loaded library: ctypes then keeps the GIL instead of
        releasing it for pythonfmu to take back (on a trivial unit 0.1-0.2 us of a 1.2 us step:
        bench_realtime's overhead section went from 1.16x to 1.09x of a bare fmpy loop). Any other FMU's
        calls release the GIL, as fmpy's do, so other Python threads run while it computes."""
        fn = self.fmu._functions[name]
        if not self._python_unit:
            return fn
        if self._gil_kept is None:
            from ctypes import PyDLL

            self._gil_kept = PyDLL(None, handle=self.fmu.dll._handle)  # no dlopen: the handle fmpy loaded
        kept = self._gil_kept[fn.__name__]
        kept.argtypes, kept.restype = fn.argtypes, fn.restype
        return kept

    def _raw_call(self, what, fn, *args):
        status = fn(self.fmu.component, *args)
        if status > 1:  # fmi2Warning / fmi3Warning: anything worse fails
            self._call(what, _raise_status, status)

    def get_values(self, vtype: str, refs: list) -> list:
        """The values of ``refs``, flat: an FMI 3 array gives all its values, row-major, in its place."""
        if not self.fmi3:
            if vtype == "String":  # fmpy gives bytes: a CSV wants the text
                return [_text(x) for x in self._call("reading outputs", self.fmu.getString, refs)]
            fn, vrs, n, values = self._prepared("Get", vtype, refs)
            self._raw_call("reading outputs", fn, vrs, n, values)
            return values[:]
        fast = self._prepared3("Get", refs)
        if fast is not None:
            fn, vrs, nr, values, n = fast
            self._raw_call("reading outputs", fn, vrs, nr, values, n)
            return values[:]
        parts = [None] * len(refs)  # per reference, its values
        for native, where in self._natives(refs).items():
            picked = [refs[i] for i in where]
            got = self._call("reading outputs", getattr(self.fmu, "get" + CALLS.get(native, native)), picked,
                             self.count(picked))
            if native == "String":
                got = [_text(x) for x in got]
            pos = 0
            for i, r in zip(where, picked):
                size = self._sizes.get(r, 1)
                parts[i], pos = got[pos: pos + size], pos + size
        return [x for part in parts for x in part]

    def getter(self, vtype: str, refs: list):
        """``get()`` -> the values of ``refs``, prepared once: the master moves the same lists every tick."""
        if self.fmi3:
            fast = self._prepared3("Get", refs)
            if fast is None:
                return lambda: self.get_values(vtype, refs)
            fn, vrs, nr, values, n = fast

            def get3():
                self._raw_call("reading outputs", fn, vrs, nr, values, n)
                return values[:]
            return get3
        if vtype == "String":
            return lambda: self.get_values(vtype, refs)
        fn, vrs, n, values = self._prepared("Get", vtype, refs)

        def get():
            self._raw_call("reading outputs", fn, vrs, n, values)
            return values[:]
        return get

    def setter(self, vtype: str, refs: list):
        """``set(values)`` for ``refs``, prepared once."""
        if self.fmi3:
            fast = self._prepared3("Set", refs)
            if fast is None:
                return lambda values: self.set_values(vtype, refs, values)
            fn, vrs, nr, buffer, n = fast
            what = f"setting {vtype} values"

            def set3(values):
                buffer[:] = values
                self._raw_call(what, fn, vrs, nr, buffer, n)
            return set3
        if vtype == "String":
            return lambda values: self.set_values(vtype, refs, values)
        fn, vrs, n, buffer = self._prepared("Set", vtype, refs)

        def set_(values):
            buffer[:] = values
            self._raw_call(f"setting {vtype} values", fn, vrs, n, buffer)
        return set_

    def set_values(self, vtype: str, refs: list, values):
        """Set ``refs`` from ``values``, flat: an FMI 3 array takes all its values, row-major, in its place."""
        values = list(values)
        if not self.fmi3:
            if vtype == "String":
                return self._call("setting String values", self.fmu.setString, refs, values)
            fn, vrs, n, buffer = self._prepared("Set", vtype, refs)
            buffer[:] = values
            return self._raw_call(f"setting {vtype} values", fn, vrs, n, buffer)
        if len(values) != self.count(refs):
            from orchestrator.errors import SimulationError

            raise SimulationError(f"unit {self.name}: {len(values)} values for {self.count(refs)} entries")
        starts, pos = [], 0
        for r in refs:
            starts.append(pos)
            pos += self._sizes.get(r, 1)
        for native, where in self._natives(refs).items():
            picked = [v for i in where for v in values[starts[i]: starts[i] + self._sizes.get(refs[i], 1)]]
            self._call(f"setting {native} values", getattr(self.fmu, "set" + CALLS.get(native, native)),
                       [refs[i] for i in where], picked)

    def _fmi2_do_step(self, fn, component):
        """FMI 2's do_step: straight to the library (fmpy's wrapper checks and logs on every call), with
        the function and the instance bound (on a trivial unit the attribute reads were about 5% of a step)."""
        def do_step(t, h):
            errors = self.errors_logged
            status = fn(component, t, h, 1)
            if status > 1:
                # the FMU asks to end the simulation, unless it said an error in that step: pythonfmu
                # answers fmi2Terminated after any failed step (our units log why and return a discard)
                if status == DISCARD and self.errors_logged == errors and self._terminated():
                    from orchestrator.errors import Finished

                    raise Finished(self.name, t + h)
                self._call(f"step at t = {t:g} s", _raise_status, status)
        return do_step

    def _terminated(self) -> bool:
        """FMI 2: after fmi2Discard, whether fmi2GetBooleanStatus(fmi2Terminated) says the FMU wants to stop."""
        from ctypes import byref

        from fmpy.fmi2 import fmi2Boolean, fmi2Terminated

        value = fmi2Boolean()
        try:
            status = self.fmu._functions["fmi2GetBooleanStatus"](self.fmu.component, fmi2Terminated, byref(value))
        except Exception:  # not implemented: a plain discard
            return False
        return status == 0 and bool(value.value)

    def _fmi3_do_step(self, fn, component):
        """FMI 3's do_step: straight to the library, as FMI 2's, with its output flags made once."""
        from ctypes import byref

        from fmpy.fmi3 import fmi3Boolean, fmi3Float64

        event, terminate, early, last = fmi3Boolean(), fmi3Boolean(), fmi3Boolean(), fmi3Float64()
        flags = (byref(event), byref(terminate), byref(early), byref(last))

        def do_step(t, h):
            status = fn(component, t, h, True, *flags)
            if status > 1:
                self._call(f"step at t = {t:g} s", _raise_status, status)
            if terminate.value:  # terminateSimulation: the run ends here, normally
                from orchestrator.errors import Finished

                raise Finished(self.name, t + h)
        return do_step

    @property
    def fixed_internal_step(self) -> float | None:
        """The step the FMU takes inside any doStep, where its model description declares one
        (FMI 3 ``fixedInternalStepSize``) and variable communication steps; else None. A doStep of k
        such steps is then the same as k of them (Master: "Steps inside one call")."""
        cs = self.md.coSimulation
        step = getattr(cs, "fixedInternalStepSize", None)
        return float(step) if step and cs.canHandleVariableCommunicationStepSize else None

    def save(self):
        return self._call("saving state", self.fmu.getFMUState)

    def restore(self, state):
        self._call("restoring state", self.fmu.setFMUState, state)

    def terminate(self):
        import shutil

        try:
            # after fmi2Error only fmi2FreeInstance is allowed (FMI 2.0.4, 2.1.3), and so it is in
            # initialization mode (a check that stops there)
            if not self.failed and self._mode == "stepping":
                self.fmu.terminate()
            if not self.fatal:  # after fmi2Fatal nothing is (ibid.): the instance and its library stay
                free_and_unload(self.fmu)
        finally:
            shutil.rmtree(self._dir, ignore_errors=True)


def free_and_unload(fmu):
    """Free fmpy's instance ``fmu`` and unload its library, once, while Python is fully alive.

    Not fmpy's freeInstance followed by freeLibrary: freeInstance unloads the library itself, and a
    second dlclose of the same handle reads glibc's freed record of it (valgrind: "Invalid read" in
    _dl_close). With that and the fault hold_pythonfmu_library avoids, a process that had run the
    three paper-size FMUs aborted at exit in 9 runs of 9 ("corrupted double-linked list").
    Between the two, collect: an exception a pythonfmu unit raised leaves cycles (traceback, frames)
    that reach into its library, and collecting them after the unload crashed the process (seen
    before the double unload was found, so perhaps its doing; kept, it costs one collection). The
    exception pythonfmu printed (PyErr_Print) also stays in sys.last_* until the next one."""
    import gc
    import sys

    free = fmu.fmi3FreeInstance if hasattr(fmu, "fmi3FreeInstance") else fmu.fmi2FreeInstance
    free(fmu.component)
    sys.last_type = sys.last_value = sys.last_traceback = None
    gc.collect()
    fmu.freeLibrary()


def stale_sources(fmu) -> list[str]:
    """Source files (relative to the tree the FMU was built from) that changed or vanished since the
    build, when the FMU records them (resources/build_info.json) and that tree is still there."""
    import hashlib
    import json
    import zipfile

    try:
        with zipfile.ZipFile(fmu) as z:
            info = json.loads(z.read("resources/build_info.json"))
        root, sources = Path(info["built_from"]), dict(info["sources"])
    except (OSError, KeyError, ValueError, TypeError, zipfile.BadZipFile):
        return []
    if not root.is_dir():
        return []
    changed = []
    for rel, digest in sources.items():
        path = root / rel
        if not path.is_file() or hashlib.sha256(path.read_bytes()).hexdigest() != digest:
            changed.append(rel)
    return changed


_HELD = {}  # content digest -> the loaded copy that keeps pythonfmu's process-wide symbols


def library_path(unzipdir, md) -> Path:
    """Where fmpy loads the co-simulation library of the FMU extracted at ``unzipdir`` from."""
    from fmpy import platform, sharedLibraryExtension

    folder = _fmi3_platform() if md.fmiVersion.startswith("3") else platform
    return Path(unzipdir, "binaries", folder, md.coSimulation.modelIdentifier + sharedLibraryExtension)


def hold_pythonfmu_library(library) -> bool:
    """Before an FMU built by pythonfmu loads its ``library``: load once per process a private copy of
    that library that never holds an instance, so that copy, and not the FMU's, is the one left at exit.
    ``library``: the library file, or an FMU archive (its co-simulation library for this platform), as
    a script that runs our FMUs in another master in-process would call it before loading them.

    Why: the library defines "unique" symbols (std::regex's), and glibc never unloads the first library
    that defines one: dlclose leaves it mapped until the process exits. At exit pythonfmu's static
    shared_ptr to its interpreter guard is destroyed before the library's destructor function assigns
    it null, which writes to the freed guard (valgrind: "Invalid read" in finalizePythonInterpreter
    from _dl_fini, on a block freed in __run_exit_handlers): a process that had run the three FMUs
    aborted at exit ("free(): corrupted unsorted chunks") in 1 run of 6, in none of 150 with this. A
    copy that never made an instance has a null pointer there, which is harmless; the FMUs' own
    libraries, no longer first, are unloaded by dlclose in the right order while Python is alive.
    Any other FMU: nothing. Returns whether the library is pythonfmu's."""
    import hashlib
    import tempfile
    import zipfile
    from ctypes import CDLL

    from fmpy import sharedLibraryExtension

    try:
        if zipfile.is_zipfile(library):
            with zipfile.ZipFile(library) as z:
                data = z.read(library_path("", model_description(library)).as_posix())
        else:
            data = Path(library).read_bytes()
    except (OSError, KeyError):
        return False  # no library for this platform: whoever loads the FMU reports it
    if b"finalizePythonInterpreter" not in data:
        return False
    digest = hashlib.sha256(data).hexdigest()
    if digest not in _HELD:
        copy = Path(tempfile.mkdtemp(prefix="norton-cosim-held-")) / f"held{sharedLibraryExtension}"
        copy.write_bytes(data)
        _HELD[digest] = CDLL(str(copy))
        copy.unlink()  # the mapping stays; no file is left behind
        copy.parent.rmdir()
    return True


WARNING = 1  # fmi2Warning and fmi3Warning
DISCARD = 2  # fmi2Discard
ERROR = 3  # fmi2Error and fmi3Error
FATAL = 4  # fmi2Fatal and fmi3Fatal. pythonfmu returns it when a unit's Python code raised, after
# releasing the unit's Python objects; its fmi2FreeInstance releases them again (a heap corruption)


def binary_value(value) -> bytes:
    """A Binary's value from a description: bytes, or its hex text ("0a1b2c")."""
    if isinstance(value, (bytes, bytearray)):
        return bytes(value)
    try:
        return bytes.fromhex(str(value))
    except ValueError:
        raise ScenarioError(f"a Binary value is written as hex digits, got {value!r}") from None


def _text(value) -> str:
    return value.decode("utf-8", "replace") if isinstance(value, bytes) else str(value)


def _raise_status(status):
    from fmpy.fmi1 import FMICallException

    raise FMICallException(function="fmi2", status=status)


def read_dependencies(fmu) -> dict:
    """Output name -> names of the inputs it depends on directly (empty: none declared)."""
    md = model_description(fmu)
    out = {}
    for unknown in md.outputs:
        deps = unknown.dependencies
        out[unknown.variable.name] = [] if deps is None else [d.name for d in deps]
    return out
