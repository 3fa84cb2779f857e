"""A resolved system (its links, ticks and port pairs) and what the rules of orchestrator/rules.py ask of
variables: names expanded to FMI 2 entries, shapes, values against declared types and ranges, the port's
optional, pipelined and version-gated quantities.

Everything here works on names and Variables, so tests can resolve a system of mock units.
"""

import re
from dataclasses import dataclass, field
import math
from fractions import Fraction
from graphlib import TopologicalSorter
from pathlib import Path

import ports
from orchestrator.description import SystemDescription

ENTRY_INDEX = re.compile(r"^(?P<base>.+?)\[(?P<idx>[\d,]+)\]$")


@dataclass(frozen=True)
class Link:
    """One value moved from an output of ``source`` unit to an input of ``target``."""

    source: str
    output: object  # Variable
    target: str
    input: object  # Variable
    gate: object = None  # a port's version Variable: the value moves only when it has changed
    condition: object = None  # the connection's Condition: the value moves only while it holds


@dataclass
class ResolvedSystem:
    description: SystemDescription
    variables: dict  # unit -> {name: Variable}
    links: list  # in dependency order
    ticks: dict  # unit -> communication step in base ticks
    base_tick: Fraction
    dependencies: dict = field(default_factory=dict)
    port_pairs: list = field(default_factory=list)  # (provider, consumer) of each port connection
    parameters: dict = field(default_factory=dict)  # unit -> what it is given: its own parameters and [body]'s

    def step_order(self) -> list[str]:
        """Units fastest first; at equal rates a port's consumer before its provider (the provider's
        step takes the consumer's port force for the interval, known at its end)."""
        graph = TopologicalSorter({u: set() for u in self.ticks})
        for provider, consumer in self.port_pairs:
            if self.ticks[provider] == self.ticks[consumer]:
                graph.add(provider, consumer)
        rank = {u: i for i, u in enumerate(graph.static_order())}
        return sorted(self.ticks, key=lambda u: (self.ticks[u], rank[u], u))

    def tick_of(self, seconds: float) -> int:
        return int(round(Fraction(seconds).limit_denominator(10**9) / self.base_tick))


def expand(names: dict, name: str) -> list[str]:
    """``name`` itself, or all entries ``name[...]`` of a vector or matrix, in index order."""
    if name in names:
        return [name]
    entries = [n for n in names if n.startswith(name + "[") and ENTRY_INDEX.match(n) and ENTRY_INDEX.match(n)["base"] == name]
    return sorted(entries, key=lambda n: tuple(int(i) for i in ENTRY_INDEX.match(n)["idx"].split(",")))


def variable_size(v) -> int:
    return getattr(v, "size", 1)


def variable_shape(v) -> tuple:
    return tuple(getattr(v, "shape", ()) or ())


def shape_text(v) -> str:
    shape = variable_shape(v)
    return f"an array of shape {list(shape)}" if shape else "a scalar"


def elements(v) -> list[str]:
    """The names of a variable's entries: its own for a scalar, ``x[i]``/``x[i,j]`` (from 1, row-major)
    for an FMI 3 array, as the FMI 2 build names its scalars."""
    import itertools

    shape = variable_shape(v)
    if not shape:
        return [v.name]
    return [ports.fmi2_entry(v.name, *(i + 1 for i in index)) for index in itertools.product(*(range(d) for d in shape))]


def flat_values(value) -> list:
    """A TOML value for an array (nested lists for a matrix) as its values, row-major; a scalar as [it]."""
    if isinstance(value, (list, tuple)):
        return [x for item in value for x in flat_values(item)]
    return [value]


def _nested_shape(value) -> tuple:
    """The shape of a TOML array of arrays (as numpy would see it), () for a scalar."""
    if not isinstance(value, list):
        return ()
    inner = {_nested_shape(x) for x in value}
    return (len(value),) + (inner.pop() if len(inner) == 1 else ("ragged",))


def parameter_problem(v, value, entries=None) -> str | None:
    """Why ``value`` cannot be given to ``v`` (an array takes a TOML array of its shape; ``entries``: the
    FMI 2 scalars a TOML array given to their base name fills), or None."""
    if entries is not None:
        if not isinstance(value, list) or len(flat_values(value)) != len(entries):
            return f"has {len(entries)} entries, got {value!r}"
        bad = [x for x in flat_values(value) if not _fits(v.type, x, _native(v))]
        return f"entries are {v.type}, got {bad[0]!r}" if bad else None
    shape = variable_shape(v)
    if shape:
        given = _nested_shape(value)
        if given not in (shape, (variable_size(v),)):
            return (f"is an array of shape {list(shape)}: give a TOML array of {variable_size(v)} values"
                    f"{' (or nested lists, row-major)' if len(shape) > 1 else ''}, got {value!r}")
        bad = [x for x in flat_values(value) if not _fits(v.type, x, _native(v))]
        return f"entries are {v.type}, got {bad[0]!r}" if bad else None
    return None if _fits(v.type, value, _native(v)) else f"is {_native(v) or v.type}, got {value!r}"


def _native(v) -> str | None:
    return getattr(v, "native", None)


# the values an FMI integer type holds (FMI 2's Integer is 32 bits; an FMI 3 Enumeration passes as Int64)
_RANGES = {"Integer": (-2**31, 2**31), "Enumeration": (-2**63, 2**63),
           **{f"Int{b}": (-2**(b - 1), 2**(b - 1)) for b in (8, 16, 32, 64)},
           **{f"UInt{b}": (0, 2**b) for b in (8, 16, 32, 64)}}


def _fits(vtype: str, value, native: str | None = None) -> bool:
    """Whether a TOML value can be given to a variable of FMI type ``vtype`` (``native``: its FMI 3 type,
    whose range an integer must lie in)."""
    if vtype == "Binary":  # hex digits
        try:
            bytes.fromhex(value)
            return True
        except (TypeError, ValueError):
            return False
    if vtype == "Real":
        return isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)
    if vtype == "Integer":
        low, high = _RANGES.get(native or "Integer", _RANGES["Integer"])
        return isinstance(value, int) and not isinstance(value, bool) and low <= value < high
    if vtype == "Boolean":
        return isinstance(value, bool)
    return isinstance(value, str)


def file_value(description_path, value: str) -> str:
    """A FilePath parameter's value as the unit gets it: relative to the description's folder."""
    return str((Path(description_path).parent / value).resolve()) if value else value


def value_problems(v, value, description_path) -> list[str]:
    """What the model description says is wrong with ``value`` for variable ``v``: outside its declared
    range, or a FilePath naming no file."""
    out = []
    if v.type in ("Real", "Integer"):
        for x in flat_values(value):
            if v.low is not None and x < v.low:
                out.append(f"{v.name} = {x} is below its declared minimum {v.low:g}")
            if v.high is not None and x > v.high:
                out.append(f"{v.name} = {x} is above its declared maximum {v.high:g}")
    if v.declared_type == ports.FILE_PATH and value:
        try:
            path = file_value(description_path, value)
            if not Path(path).is_file():
                out.append(f"{v.name}: no such file {path} (a path is relative to the description's folder)")
        except (ValueError, OSError) as exc:  # a NUL byte, a name too long, ...
            out.append(f"{v.name} = {value!r} is not a usable path ({exc})")
    return out


def stop_problems(desc: SystemDescription, ticks: dict, base_tick: Fraction, stop) -> list[str]:
    """Why a run cannot stop at ``stop`` (s): not after the start, or before the slowest unit's first step."""
    if stop is None:
        return []
    if isinstance(stop, bool) or not isinstance(stop, (int, float)) or not math.isfinite(stop):
        return [f"stop time must be a finite number of seconds, got {stop!r}"]
    if stop <= desc.start_time:
        return [f"stop time {stop:g} s is not after the start time {desc.start_time:g} s"]
    if not ticks:
        return []
    slowest = max(ticks, key=ticks.get)
    step = float(ticks[slowest] * base_tick)
    if stop - desc.start_time < step * (1 - 1e-9):
        return [f"stop time {stop:g} s comes before unit {slowest}'s first step ends ({step:g} s after the start): "
                "it would never step"]
    return []


def base_name(name: str) -> str:
    """``x`` of ``x[2]`` or ``x[1,3]``; a scalar's own name."""
    m = ENTRY_INDEX.match(name)
    return m["base"] if m else name


def entries_named(base: str, entries: list) -> str:
    """How a problem names the entries of one vector it concerns: the entry itself, or all of them at once."""
    return entries[0] if len(entries) == 1 else f"{base} ({len(entries)} entries)"


def did_you_mean(variables: dict, name: str, causality: str) -> str:
    """' (did you mean ...?)' with the closest names of that causality, or nothing."""
    import difflib

    bases = {base_name(n) for n, v in variables.items() if v.causality == causality}
    close = difflib.get_close_matches(name, sorted(bases), n=2)
    return f" (did you mean {' or '.join(repr(c) for c in close)}?)" if close else ""
