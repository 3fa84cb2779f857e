"""A description checked against its units' variables: the links the master moves, in order.

Everything here works on names and Variables, so tests can resolve a system of mock units.
"""

import re
from dataclasses import dataclass, field
import math
from fractions import Fraction
from graphlib import CycleError, TopologicalSorter
from pathlib import Path

from orchestrator.description import SystemDescription
from orchestrator.errors import ScenarioError

_INDEX = re.compile(r"^(?P<base>.+?)\[(?P<idx>[\d,]+)\]$")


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
    entries = [n for n in names if n.startswith(name + "[") and _INDEX.match(n) and _INDEX.match(n)["base"] == name]
    return sorted(entries, key=lambda n: tuple(int(i) for i in _INDEX.match(n)["idx"].split(",")))


def _size(v) -> int:
    return getattr(v, "size", 1)


def _shape(v) -> tuple:
    return tuple(getattr(v, "shape", ()) or ())


def _shape_text(v) -> str:
    shape = _shape(v)
    return f"an array of shape {list(shape)}" if shape else "a scalar"


def elements(v) -> list[str]:
    """The names of a variable's entries: its own for a scalar, ``x[i]``/``x[i,j]`` (from 1, row-major)
    for an FMI 3 array, as the FMI 2 build names its scalars."""
    import itertools

    shape = _shape(v)
    if not shape:
        return [v.name]
    return [f"{v.name}[{','.join(str(i + 1) for i in index)}]"
            for index in itertools.product(*(range(d) for d in shape))]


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
    shape = _shape(v)
    if shape:
        given = _nested_shape(value)
        if given not in (shape, (_size(v),)):
            return (f"is an array of shape {list(shape)}: give a TOML array of {_size(v)} values"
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


# port quantities a unit's inputs may go without (they keep their start values and the unit knows they
# were never set): a provider's <port>.f_eq, the equivalent force the consumer solved its force against
# (docs/design.md, "A late provider"), and a consumer's <port>.S, the provider's port spring (docs/design.md,
# "The port's spring": without it the consumer sees the damper Z alone)
OPTIONAL_PORT_INPUTS = frozenset({"f_eq", "S"})
# what a Norton port's provider publishes so that its consumer can form the next interval's equivalent itself
# (docs/design.md, "Pipelining a Norton port"): moved only from a provider whose step overlaps (``overlap =
# true``), else a consumer keeps its start values and takes the provider's equivalents as they come. B1 and D
# change only with Z, so they move with the port's version as Z does.
PIPELINE_PORT_QUANTITIES = frozenset({"f_spec", "u_free", "held", "B1", "D"})
WITH_THE_VERSION = frozenset({"Z", "S", "B1", "D"})
OVERLAP_WAIT = "overlap.wait"  # an overlapped unit's Integer output: 1 when its next step must be waited for

FILE_PATH = "FilePath"  # the declared type of a String parameter that names a file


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
    if v.declared_type == FILE_PATH and value:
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
    m = _INDEX.match(name)
    return m["base"] if m else name


def _entries(base: str, entries: list) -> str:
    """How a problem names the entries of one vector it concerns: the entry itself, or all of them at once."""
    return entries[0] if len(entries) == 1 else f"{base} ({len(entries)} entries)"


def _did_you_mean(variables: dict, name: str, causality: str) -> str:
    """' (did you mean ...?)' with the closest names of that causality, or nothing."""
    import difflib

    bases = {base_name(n) for n, v in variables.items() if v.causality == causality}
    close = difflib.get_close_matches(name, sorted(bases), n=2)
    return f" (did you mean {' or '.join(repr(c) for c in close)}?)" if close else ""


def _exclusive(desc: SystemDescription, a: Link, b: Link) -> bool:
    """Whether links ``a`` and ``b`` never move together: their conditions (the connection's, else its
    source unit's activation) read one variable and never hold together."""
    ca = a.condition or desc.units[a.source].active_when
    cb = b.condition or desc.units[b.source].active_when
    return bool(ca and cb and ca.excludes(cb))


def resolve(desc: SystemDescription, variables: dict, dependencies: dict | None = None) -> ResolvedSystem:
    """Check ``desc`` against ``variables`` (unit -> list of Variable) and order its links.

    ``dependencies``: unit -> {output: [inputs it depends on directly]}. Raises ScenarioError listing
    every problem, each naming the file, the unit and the variable.
    """
    where = str(desc.path)
    problems = []
    by_unit = {u: {v.name: v for v in vs} for u, vs in variables.items()}
    dependencies = dependencies or {}
    links = []
    port_pairs = []

    def var(unit, name, causality=None, what="variable"):
        v = by_unit[unit].get(name)
        if v is None:
            problems.append(f"{where}: unit {unit}: no {what} {name!r}")
        elif causality and v.causality != causality:
            problems.append(f"{where}: unit {unit}: {name} is {v.causality}, expected {causality}")
            return None
        return v

    # parameters (a unit's own, and [body]'s where the unit has a parameter of that name), activation
    # conditions, records
    parameters = {}
    for u in desc.units.values():
        given = dict(u.parameters)
        for p, value in desc.body.items():
            if getattr(by_unit[u.name].get(p), "causality", None) == "parameter":
                given.setdefault(p, value)
        parameters[u.name] = given
    for p in desc.body:
        if not any(getattr(vs.get(p), "causality", None) == "parameter" for vs in by_unit.values()):
            problems.append(f"{where}: [body]: no unit has a parameter {p!r}")
    for u in desc.units.values():
        for p, value in parameters[u.name].items():  # parameters, or inputs held at a fixed value
            entries = None if p in by_unit[u.name] else expand(by_unit[u.name], p)  # FMI 2 vector by base name
            v = by_unit[u.name][entries[0]] if entries else var(u.name, p, what="parameter")
            if v is not None and v.causality == "structuralParameter":
                problems.append(f"{where}: unit {u.name}: {p} is a structural parameter (it sizes arrays): this master "
                                f"runs the FMU with its model description's value {v.start}; changing it is not "
                                "supported")
            elif v is not None and v.causality not in ("parameter", "input"):
                problems.append(f"{where}: unit {u.name}: {p} is {v.causality}, expected parameter or input")
            elif v is not None and (wrong := parameter_problem(v, value, entries or None)):
                problems.append(f"{where}: unit {u.name}: parameter {p} {wrong}")
            elif v is not None:
                problems += [f"{where}: unit {u.name}: {why}" for why in value_problems(v, value, desc.path)]
        if u.active_when:
            var(u.active_when.unit, u.active_when.variable, "output", "output for active_when")
    for unit, name in desc.record_signals + desc.record_fields:
        if not expand(by_unit[unit], name):
            problems.append(f"{where}: unit {unit}: nothing named {name!r} to record")

    failed = set()  # units a connection into failed: their unconnected inputs follow from that problem
    for c in desc.connections:
        (a, pa), (b, pb) = c.source, c.target
        if c.kind == "signal":
            outs, ins = expand(by_unit[a], pa), expand(by_unit[b], pb)
            if not outs or not ins:
                unit, name, what = (a, pa, "output") if not outs else (b, pb, "input")
                problems.append(f"{where}: unit {unit}: no {what} {name!r}{_did_you_mean(by_unit[unit], name, what)}")
                failed.add(b)
                continue
            wrong = [(u, n, c) for u, names, c in ((a, outs, "output"), (b, ins, "input")) for n in names[:1]
                     if by_unit[u][n].causality != c]
            if wrong:
                problems += [f"{where}: unit {u}: {n} is {by_unit[u][n].causality}, not an {c}" for u, n, c in wrong]
                continue
            arrays = [(u, n) for u, names in ((a, outs), (b, ins)) for n in names[:1] if _shape(by_unit[u][n])]
            if arrays and (len(outs) != 1 or len(ins) != 1):
                (u, n), = arrays[:1]
                problems.append(f"{where}: {u}.{n} is an array and the other side is not: an FMI 3 array moves "
                                "whole, to an array of the same shape (build both units for the same FMI version)")
                continue
            if arrays and _shape(by_unit[a][outs[0]]) != _shape(by_unit[b][ins[0]]):
                problems.append(f"{where}: {a}.{pa} is {_shape_text(by_unit[a][outs[0]])} but {b}.{pb} is "
                                f"{_shape_text(by_unit[b][ins[0]])}: an array moves whole, to one of its shape")
                continue
            if len(outs) != len(ins):
                problems.append(f"{where}: {a}.{pa} has {len(outs)} entries but {b}.{pb} has {len(ins)}")
                continue
            for o, i in zip(outs, ins):
                vo, vi = var(a, o, "output"), var(b, i, "input")
                if vo and vi:
                    if vo.type != vi.type:
                        problems.append(f"{where}: {a}.{o} is {vo.type} but {b}.{i} is {vi.type}")
                    else:
                        links.append(Link(a, vo, b, vi, condition=c.condition))
            continue
        # port connection: both ways, by name under the prefixes
        sides = {a: pa, b: pb}
        f_eq0 = {u: expand(by_unit[u], f"{p}.f_eq0") for u, p in sides.items()}
        providers = [u for u, p in sides.items() if f_eq0[u] and by_unit[u][f_eq0[u][0]].causality == "output"]
        if len(providers) == 2:
            problems.append(f"{where}: {a}.{pa} and {b}.{pb} are both providers (both output {pa}.f_eq0)")
            continue
        if len(providers) == 1:
            port_pairs.append((providers[0], b if providers[0] == a else a))
        sizes = {u: sum(_size(by_unit[u][n]) for n in f_eq0[u]) for u, p in sides.items()}
        if 0 in sizes.values() and len(set(sizes.values())) > 1:
            norton, plain = (a, b) if sizes[a] else (b, a)
            problems.append(f"{where}: {norton}.{sides[norton]} is a Norton port (it has f_eq0) but "
                            f"{plain}.{sides[plain]} is not")
            continue
        if len(set(sizes.values())) > 1:
            problems.append(f"{where}: port sizes differ: {a}.{pa} has n = {sizes[a]}, {b}.{pb} has n = {sizes[b]}")
            continue
        arrays = {u: any(_shape(v) for n, v in by_unit[u].items() if n.startswith(p + ".")) for u, p in sides.items()}
        entries = {u: any(_INDEX.match(n) for n in by_unit[u] if n.startswith(p + ".")) for u, p in sides.items()}
        if arrays[a] != arrays[b] and (entries[a] or entries[b]):
            fmi3, fmi2 = (a, b) if arrays[a] else (b, a)
            problems.append(f"{where}: {fmi3}.{sides[fmi3]} has array variables (FMI 3) but {fmi2}.{sides[fmi2]} has "
                            "scalar entries (FMI 2): a port joins units built for the same FMI version")
            failed.update((a, b))
            continue
        for src, dst in ((a, b), (b, a)):
            ps, pd = sides[src], sides[dst]
            # a condition holds back what the provider offers; what the consumer returns always moves
            condition = c.condition if not providers or providers[0] == src else None
            outs = {n[len(ps) + 1:]: v for n, v in by_unit[src].items() if n.startswith(ps + ".")
                    and v.causality == "output"}
            ins = {n[len(pd) + 1:]: v for n, v in by_unit[dst].items() if n.startswith(pd + ".")
                   and v.causality == "input"}
            overlapped = desc.units[src].overlap
            for rest, vi in ins.items():
                vo = outs.get(rest)
                if base_name(rest) in PIPELINE_PORT_QUANTITIES and not (overlapped and vo is not None):
                    continue  # the consumer takes the provider's equivalents as they come
                if vo is None and base_name(rest) in OPTIONAL_PORT_INPUTS:
                    continue  # the other side does not give it: the input keeps its start value
                if vo is None:
                    problems.append(f"{where}: unit {dst}: input {pd}.{rest} has no matching output {ps}.{rest} in {src}")
                elif vo.type != vi.type:
                    problems.append(f"{where}: {src}.{ps}.{rest} is {vo.type} but {dst}.{pd}.{rest} is {vi.type}")
                elif _shape(vo) != _shape(vi):
                    problems.append(f"{where}: {src}.{ps}.{rest} is {_shape_text(vo)} but {dst}.{pd}.{rest} is "
                                    f"{_shape_text(vi)}")
                else:
                    # a port's impedance changes only with its version (DESIGN.md section 4), and the
                    # version itself needs moving only when it changes
                    is_z = base_name(rest) in WITH_THE_VERSION
                    gate = by_unit[src].get(f"{ps}.version") if is_z or rest == "version" else None
                    links.append(Link(src, vo, dst, vi, gate, condition))

    # every input has a source (a link, or a fixed value in parameters); several only when their units
    # are never active together
    for c in desc.connections:
        if c.condition:
            var(c.condition.unit, c.condition.variable, "output", "output for active_when")
    sources = {}
    for link in links:
        sources.setdefault((link.target, link.input.name), []).append(link)
    for unit, names in by_unit.items():
        unconnected = {}  # base name -> its entries not connected
        clashing = {}  # (base name, its sources) -> its entries with sources that can be active together
        for name, v in names.items():
            if v.causality != "input":
                continue
            src = sources.get((unit, name), [])
            if not src and base_name(name).rpartition(".")[2] in OPTIONAL_PORT_INPUTS | PIPELINE_PORT_QUANTITIES:
                continue  # an optional port quantity (a tool port given fixed values, or a consumer without it)
            if not src and name not in parameters[unit] and base_name(name) not in parameters[unit]:
                # (a fixed value counts as a source; an FMI 2 vector may be given by its base name)
                unconnected.setdefault(base_name(name), []).append(name)
            elif len(src) > 1 and not all(_exclusive(desc, x, y) for i, x in enumerate(src) for y in src[i + 1:]):
                clashing.setdefault((base_name(name), ", ".join(x.source for x in src)), []).append(name)
        for (base, units), entries in clashing.items():
            problems.append(f"{where}: unit {unit}: input {_entries(base, entries)} has two sources ({units}) "
                            "that can be active together")
        if unit in failed:
            continue
        for base, entries in unconnected.items():
            problems.append(f"{where}: unit {unit}: input {_entries(base, entries)} is not connected "
                            "(connect it, or give it a value under parameters)")

    # steps on a common integer tick, resolved to 1 ns (a step or tick below that is refused, not divided by)
    steps = {u.name: Fraction(u.step).limit_denominator(10**9) for u in desc.units.values() if u.step}
    for u, s in list(steps.items()):
        if s <= 0:
            problems.append(f"{where}: unit {u}: step {desc.units[u].step} s is below the master's 1 ns resolution")
            del steps[u]
    tick = Fraction(desc.base_tick).limit_denominator(10**9) if desc.base_tick else (min(steps.values()) if steps
                                                                                       else Fraction(1))
    if tick <= 0:
        problems.append(f"{where}: base_tick {desc.base_tick} s is below the master's 1 ns resolution")
        tick = Fraction(1)
    ticks = {}
    for u, s in steps.items():
        ratio = s / tick
        if ratio > 10**12:
            problems.append(f"{where}: unit {u}: step {float(s)} s is more than 1e12 base ticks of {float(tick)} s")
            ticks[u] = 1
            continue
        if abs(ratio - round(ratio)) > 1e-9 * max(1, ratio) or round(ratio) < 1:
            problems.append(f"{where}: unit {u}: step {float(s)} s is not a whole multiple of the base tick "
                            f"{float(tick)} s")
        ticks[u] = max(1, int(round(ratio)))

    problems += [f"{where}: {p}" for p in stop_problems(desc, ticks, tick, desc.stop_time)]
    problems += [f"{where}: {p}" for p in overlap_problems(desc, by_unit, ticks, links, port_pairs)]
    ordered = []
    if not problems:
        ordered = _order(links, dependencies, problems, where)
    if problems:
        raise ScenarioError(problems)
    return ResolvedSystem(desc, by_unit, ordered, ticks, tick, dependencies, port_pairs, parameters)


def overlap_problems(desc: SystemDescription, by_unit: dict, ticks: dict, links: list, port_pairs: list) -> list[str]:
    """What keeps the units marked ``overlap = true`` from stepping while the faster units step: the master
    supports one, the slowest, whose step is a whole multiple of every other's, with the fast-first
    algorithm; it says when a step must be waited for (OVERLAP_WAIT), and each Norton port it provides
    carries the pipelining quantities to its consumer, which forms its equivalents from them."""
    overlapped = [u for u in desc.units.values() if u.overlap]
    if not overlapped:
        return []
    out = []
    if len(overlapped) > 1:
        out.append(f"units {', '.join(u.name for u in overlapped)}: overlap = true on more than one unit (the "
                   "master overlaps one, the slowest)")
    if desc.algorithm != "fast-first":
        out.append(f"overlap = true needs algorithm = \"fast-first\", not {desc.algorithm!r}")
    for u in overlapped[:1]:
        k = ticks.get(u.name)
        slower = [o for o, t in ticks.items() if o != u.name and k is not None and (t >= k or k % t)]
        if slower:
            out.append(f"unit {u.name}: overlap = true needs the slowest unit, whose step is a whole multiple of "
                       f"every other's; not so for {', '.join(slower)}")
        wait = by_unit[u.name].get(OVERLAP_WAIT)
        if wait is None or wait.causality != "output" or wait.type != "Integer":
            out.append(f"unit {u.name}: overlap = true, but it has no Integer output {OVERLAP_WAIT} (1 when its next "
                       "step must be waited for): its FMU cannot say when stepping it alongside the others is exact")
        # each of its Norton ports that offers the pipelining quantities must carry them all (a port that
        # offers none, the coarse mesh's tool port, serves only while the unit's overlap.wait is 1)
        for provider, consumer in port_pairs:
            if provider != u.name:
                continue
            moved = {base_name(x.output.name): x for x in links if x.source == provider and x.target == consumer}
            for port in sorted({n[: -len(".f_eq0")] for n in moved if n.endswith(".f_eq0")}):
                offered = any(expand(by_unit[provider], f"{port}.{q}") for q in PIPELINE_PORT_QUANTITIES)
                missing = sorted(q for q in PIPELINE_PORT_QUANTITIES if f"{port}.{q}" not in moved)
                if not offered and moved[f"{port}.f_eq0"].condition is not None:
                    continue  # serves only sometimes: the unit waits then (its overlap.wait)
                if offered and missing:
                    out.append(f"unit {u.name}: overlap = true, but its port {port} to {consumer} does not carry "
                               f"{', '.join(missing)} ({consumer} has no such inputs: an FMI 2 build has none), so "
                               f"{consumer} could not form the port's equivalents itself")
                elif not offered:
                    out.append(f"unit {u.name}: overlap = true, but it offers no pipelining data on its port {port} "
                               f"({', '.join(sorted(PIPELINE_PORT_QUANTITIES))}; an FMI 2 build has none)")
    return out


def _order(links, dependencies, problems, where):
    """Links sorted so that an output is read after the inputs it depends on were set; loops are errors.

    A link's depth is the length of the longest chain of direct feedthrough behind it; links move in
    order of depth, and in description order within one depth. Outputs with the same inputs behind
    them (a port's outputs behind a wide port's 18,000 inputs) share one junction in the graph, so it
    has as many edges as there are links, not their product.
    """
    into = {}
    for i, link in enumerate(links):
        into.setdefault((link.target, link.input.name), []).append(i)
    junctions, behind = {}, {}  # (unit, its inputs) -> junction number; link -> junction
    for i, link in enumerate(links):
        deps = tuple(dependencies.get(link.source, {}).get(link.output.name, []))
        preds = None
        if deps:
            key = (link.source, deps)
            if key not in junctions:
                preds = [j for dep in deps for j in into.get((link.source, dep), [])]
                junctions[key] = (len(junctions), preds)
            number, preds = junctions[key]
            if preds:
                behind[i] = number
    preds_of = {number: preds for number, preds in junctions.values() if preds}
    graph = TopologicalSorter()
    for i, number in behind.items():
        graph.add(("link", i), ("junction", number))
    for number, preds in preds_of.items():
        graph.add(("junction", number), *(("link", j) for j in preds))
    try:
        order = list(graph.static_order())
    except CycleError as exc:
        cycle = [node[1] for node in exc.args[1][:-1] if node[0] == "link"]  # its first node ends it again
        names = " -> ".join(f"{links[i].source}.{links[i].output.name}" for i in cycle)
        problems.append(f"{where}: direct-feedthrough loop between units: {names}")
        return []
    depth = dict.fromkeys(range(len(links)), 0)
    junction_depth = {}
    for kind, k in order:  # predecessors come first
        if kind == "junction":
            junction_depth[k] = max(depth[j] for j in preds_of[k])
        elif k in behind:
            depth[k] = 1 + junction_depth[behind[k]]
    return [links[i] for i in sorted(range(len(links)), key=lambda i: (depth[i], i))]
