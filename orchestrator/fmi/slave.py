"""The slave adapter over fmpy, for FMI 2 and FMI 3 co-simulation FMUs."""

import math
from pathlib import Path

from orchestrator.errors import ScenarioError
from orchestrator.fmi.files import (CALLS, DISCARD, ERROR, FATAL, WARNING, raise_status, as_text, binary_value,
                                    kind, model_description, shape_of)
from orchestrator.fmi.library import free_and_unload, hold_pythonfmu_library, library_path
from orchestrator.system import flat_values


class FmuSlave:
    """An FMI 2 or FMI 3 co-simulation FMU behind the slave protocol (set up, set/get, step, state):
    ``FmuSlave(path, ...)`` makes the class of the FMU's version, Fmi2Slave or Fmi3Slave, which differ in
    how they instantiate, enter initialization, move values and step; the rest is shared here.

    Values are exchanged by the FMI 2 type names (Real, Integer, Boolean); FMI 3's Float32/Float64,
    the integer types and Boolean map onto them. Messages the FMU logs are kept; a failing call raises
    SimulationError carrying them, so a Python error inside a unit reaches the user with its own text.

    Args:
        path: the .fmu file. name: instance name. parameters: start values by variable name.
    """

    def __new__(cls, path, name: str = "", parameters: dict | None = None):
        """FmuSlave(path, ...) is the FMU's version's class: Fmi3Slave or Fmi2Slave."""
        if cls is FmuSlave:
            p = Path(path)
            if p.is_file():
                md = model_description(p)
                cls = Fmi3Slave if md.fmiVersion.startswith("3") else Fmi2Slave
        return super().__new__(cls)

    def __init__(self, path, name: str, parameters: dict | None = None):
        from fmpy import extract

        self.path, self.name = Path(path), name
        if not self.path.is_file():
            raise ScenarioError(f"{self.path}: no such FMU (unit {name})")
        self.md = model_description(self.path)
        if self.md.coSimulation is None:
            raise ScenarioError(f"{self.path}: unit {name} is not a co-simulation FMU")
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
        self._instantiate(args)
        self._buffers = {}
        self._mode = "instantiated"  # then "initializing" (configure), "stepping" (setup)

    def _keep_message(self, message, status=0):
        text = as_text(message)
        self.messages.append(text)
        if status == WARNING and text not in self.warnings:  # said once each: the run prints them at the end
            self.warnings.append(text)
        if status >= ERROR:
            self.errors_logged += 1

    def _call(self, what, fn, *args):
        try:
            return fn(*args)
        except Exception as exc:
            from orchestrator.errors import SimulationError

            self.failed = True
            self.fatal = self.fatal or getattr(exc, "status", None) == FATAL
            recent = dict.fromkeys(_said(m) for m in self.messages[-4:] if m.strip())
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
        self._enter_initialization(start_time)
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
        return len(refs)

    @property
    def fixed_internal_step(self) -> float | None:
        """The step the FMU takes inside any doStep, where its model description declares one (FMI 3);
        else None."""
        return None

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
            self._call(what, raise_status, status)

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




def _said(message: str) -> str:
    """A logged message on one line, without a traceback after it: pythonfmu writes what failed on the
    first line and the exception's repr on the next ("[doStep] PyObject_CallMethod\nRuntimeError('...')"),
    which was dropped; our facades write the exception first and its traceback after (kept in error.txt)."""
    lines = []
    for line in message.splitlines():
        if line.startswith("Traceback (most recent call last)"):
            break
        if line.strip():
            lines.append(line.strip())
    return " ".join(lines)


class Fmi2Slave(FmuSlave):
    """An FMI 2 co-simulation FMU: its values are scalars, moved through ctypes buffers built once."""

    fmi3 = False

    def _instantiate(self, args):
        from fmpy.fmi2 import FMU2Slave

        self.fmu = FMU2Slave(**args)
        self._call("instantiation", self.fmu.instantiate, False, self._fmi2_callbacks(), True)
        self.do_step = self._fmi2_do_step(self._function("fmi2DoStep"), self.fmu.component)
        self._sizes = {}

    def _enter_initialization(self, start_time):
        self._call("setup", self.fmu.setupExperiment, None, start_time)
        self._call("initialization", self.fmu.enterInitializationMode)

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

    def get_values(self, vtype: str, refs: list) -> list:
        """The values of ``refs``."""
        if vtype == "String":  # fmpy gives bytes: a CSV wants the text
            return [as_text(x) for x in self._call("reading outputs", self.fmu.getString, refs)]
        fn, vrs, n, values = self._prepared("Get", vtype, refs)
        self._raw_call("reading outputs", fn, vrs, n, values)
        return values[:]

    def getter(self, vtype: str, refs: list):
        """``get()`` -> the values of ``refs``, prepared once: the master moves the same lists every tick."""
        if vtype == "String":
            return lambda: self.get_values(vtype, refs)
        fn, vrs, n, values = self._prepared("Get", vtype, refs)

        def get():
            self._raw_call("reading outputs", fn, vrs, n, values)
            return values[:]
        return get

    def setter(self, vtype: str, refs: list):
        """``set(values)`` for ``refs``, prepared once."""
        if vtype == "String":
            return lambda values: self.set_values(vtype, refs, values)
        fn, vrs, n, buffer = self._prepared("Set", vtype, refs)

        def set_(values):
            buffer[:] = values
            self._raw_call(f"setting {vtype} values", fn, vrs, n, buffer)
        return set_

    def set_values(self, vtype: str, refs: list, values):
        """Set ``refs`` from ``values``."""
        values = list(values)
        if vtype == "String":
            return self._call("setting String values", self.fmu.setString, refs, values)
        fn, vrs, n, buffer = self._prepared("Set", vtype, refs)
        buffer[:] = values
        return self._raw_call(f"setting {vtype} values", fn, vrs, n, buffer)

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
                self._call(f"step at t = {t:g} s", raise_status, status)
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


class Fmi3Slave(FmuSlave):
    """An FMI 3 co-simulation FMU: each quantity may be an array, moved as one block of its native type."""

    fmi3 = True

    def _instantiate(self, args):
        from fmpy.fmi3 import FMU3Slave

        self.fmu = FMU3Slave(**args)
        self._keep = self._fmi3_logger()
        self._call("instantiation", self.fmu.instantiate, False, True, False, False, self._keep)
        self.do_step = self._fmi3_do_step(self._function("fmi3DoStep"), self.fmu.component)
        self._native = {v.valueReference: v.type for v in self.md.modelVariables}  # FMI 3 type names
        by_vr = {v.valueReference: v for v in self.md.modelVariables}
        self._sizes = {v.valueReference: math.prod(shape_of(v, by_vr)) for v in self.md.modelVariables
                       if getattr(v, "dimensions", None)}

    def _enter_initialization(self, start_time):
        self._call("initialization", self.fmu.enterInitializationMode, None, start_time)

    def _fmi3_logger(self):
        def log(environment, status, category, message):
            self._keep_message(message, status)

        return log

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

    def get_values(self, vtype: str, refs: list) -> list:
        """The values of ``refs``, flat: an FMI 3 array gives all its values, row-major, in its place."""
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
                got = [as_text(x) for x in got]
            pos = 0
            for i, r in zip(where, picked):
                size = self._sizes.get(r, 1)
                parts[i], pos = got[pos: pos + size], pos + size
        return [x for part in parts for x in part]

    def getter(self, vtype: str, refs: list):
        """``get()`` -> the values of ``refs``, prepared once: the master moves the same lists every tick."""
        fast = self._prepared3("Get", refs)
        if fast is None:
            return lambda: self.get_values(vtype, refs)
        fn, vrs, nr, values, n = fast

        def get3():
            self._raw_call("reading outputs", fn, vrs, nr, values, n)
            return values[:]
        return get3

    def setter(self, vtype: str, refs: list):
        """``set(values)`` for ``refs``, prepared once."""
        fast = self._prepared3("Set", refs)
        if fast is None:
            return lambda values: self.set_values(vtype, refs, values)
        fn, vrs, nr, buffer, n = fast
        what = f"setting {vtype} values"

        def set3(values):
            buffer[:] = values
            self._raw_call(what, fn, vrs, nr, buffer, n)
        return set3

    def set_values(self, vtype: str, refs: list, values):
        """Set ``refs`` from ``values``, flat: an FMI 3 array takes all its values, row-major, in its place."""
        values = list(values)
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

    def _fmi3_do_step(self, fn, component):
        """FMI 3's do_step: straight to the library, as FMI 2's, with its output flags made once."""
        from ctypes import byref

        from fmpy.fmi3 import fmi3Boolean, fmi3Float64

        event, terminate, early, last = fmi3Boolean(), fmi3Boolean(), fmi3Boolean(), fmi3Float64()
        flags = (byref(event), byref(terminate), byref(early), byref(last))

        def do_step(t, h):
            status = fn(component, t, h, True, *flags)
            if status > 1:
                self._call(f"step at t = {t:g} s", raise_status, status)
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
