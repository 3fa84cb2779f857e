"""System descriptions: units, connections, timing and what to record, read from TOML and checked.

    name = "palpation"
    stop_time = 3.0                    # s
    output_interval = 0.01             # s, signals are recorded at this rate
    real_time = false

    [body]                             # given to every unit that has a parameter of that name
    E = 5e3
    nu = 0.45

    [units.coarse]
    fmu = "../../fmus/build/CoarseMesh.fmu"   # relative to this file
    step = 0.01
    parameters = { E = 5e3 }

    [units.fine0]
    fmu = "../../fmus/build/FineMesh.fmu"
    step = 0.001
    parameters = { region_index = 0 }
    active_when = "coarse.active_region == 0"

    [[connections]]
    ports = ["coarse.region", "fine0.region"]      # every output under one prefix to the same input under the other
    [[connections]]
    signal = ["coarse.active_region", "fine0.active_region"]   # from, to; a vector name covers all its entries

    [record]
    signals = ["device.rendered_force", "device.tool.position"]
    fields = ["coarse.field.u"]

This module checks the description on its own (shapes, types, names of units); orchestrator.system
checks it against the FMUs. Every problem is collected and reported at once.
"""

import re
import tomllib
from dataclasses import dataclass, field
from pathlib import Path

from orchestrator.errors import ScenarioError

_CONDITION = re.compile(r"^\s*(?P<unit>\w+)\.(?P<var>[\w.\[\],]+)\s*(?P<op>==|!=)\s*(?P<value>-?\d+)\s*$")
_UNIT_KEYS = {"fmu", "step", "parameters", "active_when", "overlap"}
_NAME = re.compile(r"^[A-Za-z0-9_][A-Za-z0-9_.-]*$")
_RECORD_KEYS = {"signals", "fields"}
# one process for every unit; a worker process each; the fastest unit (the device) in a worker on the wall
# clock and the others in the master's process (real time implied: orchestrator/paced.py)
EXECUTIONS = ("sequential", "concurrent", "haptic-loop")
_TOP_KEYS = {"name", "stop_time", "start_time", "output_interval", "real_time", "base_tick", "units", "connections",
             "record", "visual_interval", "algorithm", "body", "execution"}
ALGORITHMS = ("fast-first", "jacobi")


@dataclass(frozen=True)
class Condition:
    """``unit.variable == value`` or, ``negated``, ``unit.variable != value`` (Integer)."""

    unit: str
    variable: str
    value: int
    negated: bool = False

    def holds(self, value) -> bool:
        return (value == self.value) != self.negated

    def excludes(self, other: "Condition") -> bool:
        """Whether this and ``other`` never hold together (one variable, incompatible values)."""
        if (self.unit, self.variable) != (other.unit, other.variable):
            return False
        if self.negated and other.negated:
            return False
        if self.negated or other.negated:
            return self.value == other.value
        return self.value != other.value

    def __str__(self) -> str:
        """As a description writes it."""
        return f"{self.unit}.{self.variable} {'!=' if self.negated else '=='} {self.value}"


@dataclass(frozen=True)
class UnitSpec:
    name: str
    fmu: Path
    step: float
    parameters: dict = field(default_factory=dict)
    active_when: Condition | None = None
    # steps while the faster units step its next interval; its outputs reach them one of its steps later
    # (orchestrator/master.py, docs/design.md "Overlapping the coarse mesh's step")
    overlap: bool = False


@dataclass(frozen=True)
class ConnectionSpec:
    """kind "ports" joins two prefixes both ways; kind "signal" moves one variable (or vector) one way.
    With ``condition`` its values move only while that Integer output has that value (a provider that
    serves only sometimes: the coarse mesh's tool port while the tool is over no child region)."""

    kind: str
    source: tuple  # (unit, name)
    target: tuple
    condition: Condition | None = None


@dataclass(frozen=True)
class SystemDescription:
    name: str
    path: Path
    units: dict
    connections: list
    stop_time: float
    start_time: float = 0.0
    output_interval: float | None = None
    visual_interval: float | None = None
    real_time: bool = False
    base_tick: float | None = None
    record_signals: list = field(default_factory=list)
    record_fields: list = field(default_factory=list)
    algorithm: str = "fast-first"  # or "jacobi": every unit steps on the values of the last tick (as libcosim)
    body: dict = field(default_factory=dict)  # parameters for every unit that has them (a unit's own win)
    execution: str = "sequential"  # or "concurrent": each unit in a worker process of its own (orchestrator/workers.py)


def _number(problems, where, value, positive=True, allow_zero=False):
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        problems.append(f"{where}: must be a number, got {value!r}")
        return None
    if positive and (value < 0 or (value == 0 and not allow_zero)):
        problems.append(f"{where}: must be {'non-negative' if allow_zero else 'positive'}, got {value}")
        return None
    return float(value)


BUILT_FMUS = ("CoarseMesh.fmu", "FineMesh.fmu", "HapticDevice.fmu", "Cutting.fmu")  # what `norton-cosim build` writes


def missing_fmu(path: Path) -> str:
    """Why an FMU path names no file, and what to do: build it only when the path is right."""
    if path.parent.is_dir() and path.name in BUILT_FMUS:
        return f"FMU file {path} is not built yet (`make fmus` or `norton-cosim build --out {path.parent}` writes it)"
    if not path.parent.is_dir():
        return (f"FMU file {path} does not exist, nor does its folder {path.parent} (a path is relative to the "
                "description's folder)")
    return f"FMU file {path} does not exist (a path is relative to the description's folder)"


def _condition(problems, where, text) -> "Condition | None":
    """``unit.variable == integer`` (or ``!=``) parsed, or None with the problem noted."""
    m = _CONDITION.match(str(text))
    if not m:
        problems.append(f"{where}: active_when must read 'unit.variable == integer' (or '!= integer'), got {text!r}")
        return None
    return Condition(m["unit"], m["var"], int(m["value"]), m["op"] == "!=")


def _split(problems, where, text, units):
    if not isinstance(text, str) or "." not in text:
        problems.append(f"{where}: expected 'unit.variable', got {text!r}")
        return None
    unit, name = text.split(".", 1)
    if unit not in units:
        problems.append(f"{where}: unknown unit {unit!r} (units: {', '.join(sorted(units)) or 'none'})")
        return None
    return unit, name


def load_description(path) -> SystemDescription:
    """Read and check a system description; raises ScenarioError listing every problem."""
    path = Path(path)
    try:
        data = tomllib.loads(path.read_text())
    except FileNotFoundError:
        raise ScenarioError(f"{path}: no such system description") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise ScenarioError(f"{path}: cannot read ({exc})") from None
    except tomllib.TOMLDecodeError as exc:
        raise ScenarioError(f"{path}: not valid TOML: {exc}") from None
    return parse_description(data, path)


def parse_description(data: dict, path: Path) -> SystemDescription:
    problems = []
    where = str(path)
    for key in sorted(set(data) - _TOP_KEYS):
        problems.append(f"{where}: unknown key {key!r}")
    units_data = data.get("units")
    if not isinstance(units_data, dict) or not units_data:
        problems.append(f"{where}: no [units.NAME] tables")
        units_data = {}
    units, missing = {}, {}  # missing: FMU path -> the units that name it (one message each)
    for name, spec in units_data.items():
        w = f"{where}: unit {name}"
        if not isinstance(spec, dict):
            problems.append(f"{w}: must be a table")
            continue
        for key in sorted(set(spec) - _UNIT_KEYS):
            problems.append(f"{w}: unknown key {key!r}")
        fmu = spec.get("fmu")
        if not isinstance(fmu, str) or not fmu:
            problems.append(f"{w}: 'fmu' must name an FMU file")
            fmu_path = None
        else:
            try:
                fmu_path = (path.parent / fmu).resolve()
                if not fmu_path.is_file():
                    missing.setdefault(fmu_path, []).append(name)
            except (ValueError, OSError) as exc:  # a NUL byte, a name too long, ...
                problems.append(f"{w}: 'fmu' = {fmu!r} is not a usable path ({exc})")
                fmu_path = None
        step = _number(problems, f"{w}: step", spec.get("step", None)) if "step" in spec else None
        if "step" not in spec:
            problems.append(f"{w}: 'step' (communication step, s) is missing")
        parameters = spec.get("parameters", {})
        if not isinstance(parameters, dict):
            problems.append(f"{w}: 'parameters' must be a table")
            parameters = {}
        condition = _condition(problems, w, spec["active_when"]) if "active_when" in spec else None
        overlap = spec.get("overlap", False)
        if not isinstance(overlap, bool):
            problems.append(f"{w}: overlap must be true or false, got {overlap!r}")
            overlap = False
        units[name] = UnitSpec(name, fmu_path, step, dict(parameters), condition, overlap)
    for fmu_path, names in missing.items():
        problems.append(f"{where}: unit{'s' if len(names) > 1 else ''} {', '.join(names)}: {missing_fmu(fmu_path)}")
    for u in units.values():
        if u.active_when and u.active_when.unit not in units:
            problems.append(f"{where}: unit {u.name}: active_when names unknown unit {u.active_when.unit!r}")

    connections = []
    connection_list = data.get("connections", [])
    if not isinstance(connection_list, list):
        problems.append(f"{where}: connections must be a list of tables ([[connections]])")
        connection_list = []
    for i, c in enumerate(connection_list):
        w = f"{where}: connection {i + 1}"
        if not isinstance(c, dict) or len([k for k in ("ports", "signal") if k in c]) != 1:
            problems.append(f"{w}: must have exactly one of 'ports' or 'signal'")
            continue
        for key in sorted(set(c) - {"ports", "signal", "active_when"}):
            problems.append(f"{w}: unknown key {key!r}")
        kind = "ports" if "ports" in c else "signal"
        ends = c[kind]
        if not isinstance(ends, list) or len(ends) != 2:
            problems.append(f"{w}: {kind} must list two ends, got {ends!r}")
            continue
        condition = _condition(problems, w, c["active_when"]) if "active_when" in c else None
        if condition and condition.unit not in units:
            problems.append(f"{w}: active_when names unknown unit {condition.unit!r}")
            condition = None
        a, b = (_split(problems, w, e, units) for e in ends)
        if a and b:
            if a[0] == b[0]:
                problems.append(f"{w}: joins unit {a[0]} to itself")
            connections.append(ConnectionSpec(kind, a, b, condition))

    stop = _number(problems, f"{where}: stop_time", data.get("stop_time")) if "stop_time" in data else None
    if "stop_time" not in data:
        problems.append(f"{where}: stop_time is missing")
    start = _number(problems, f"{where}: start_time", data.get("start_time", 0.0), allow_zero=True)
    if stop is not None and start is not None and stop <= start:
        problems.append(f"{where}: stop_time {stop} is not after start_time {start}")
    interval = _number(problems, f"{where}: output_interval", data["output_interval"]) \
        if "output_interval" in data else None
    visual = _number(problems, f"{where}: visual_interval", data["visual_interval"]) \
        if "visual_interval" in data else None
    tick = _number(problems, f"{where}: base_tick", data["base_tick"]) if "base_tick" in data else None
    real_time = data.get("real_time", False)
    if not isinstance(real_time, bool):
        problems.append(f"{where}: real_time must be true or false")
    record = data.get("record", {})
    signals, fields = [], []
    if not isinstance(record, dict):
        problems.append(f"{where}: [record] must be a table")
        record = {}
    for key in sorted(set(record) - _RECORD_KEYS):
        problems.append(f"{where}: [record]: unknown key {key!r}")
    for kind, out in (("signals", signals), ("fields", fields)):
        names = record.get(kind, [])
        if not isinstance(names, list):
            problems.append(f"{where}: record.{kind} must be a list of 'unit.variable' names")
            names = []
        for text in names:
            end = _split(problems, f"{where}: record.{kind}", text, units)
            if end:
                out.append(end)
    name = data.get("name", path.stem)
    if not isinstance(name, str) or not _NAME.match(name):
        problems.append(f"{where}: name {name!r} must be letters, digits, '_', '.' or '-' (it names the results "
                        "folder)")
    algorithm = data.get("algorithm", "fast-first")
    if algorithm not in ALGORITHMS:
        problems.append(f"{where}: algorithm must be one of {', '.join(ALGORITHMS)}, got {algorithm!r}")
    body = data.get("body", {})
    if not isinstance(body, dict):
        problems.append(f"{where}: [body] must be a table of parameters (E = 5e3, ...)")
        body = {}
    for key, value in body.items():
        if isinstance(value, dict):
            problems.append(f"{where}: [body]: {key} must be a value, got a table")
    execution = data.get("execution", "sequential")
    if execution not in EXECUTIONS:
        problems.append(f"{where}: execution must be one of {', '.join(EXECUTIONS)}, got {execution!r}")
    if problems:
        raise ScenarioError(problems)
    return SystemDescription(name, path, units, connections, stop, start, interval,
                             visual, real_time, tick, signals, fields, algorithm, dict(body), execution)
