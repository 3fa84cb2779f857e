"""The rules a system description must pass against its units' variables, and resolve(), which runs
them in turn and orders the links the master moves. Each rule takes the Checking of one description
(where it came from, each unit's variables by name, the problems found so far) and adds what it finds;
every problem names the file, the unit and the variable, and all of them are reported at once.
"""

from dataclasses import dataclass, field
from fractions import Fraction
from graphlib import CycleError, TopologicalSorter

import ports
from orchestrator.conformance import check_port
from orchestrator.description import SystemDescription
from orchestrator.errors import ScenarioError
from orchestrator.system import (ENTRY_INDEX, Link, ResolvedSystem, did_you_mean, entries_named, variable_shape,
                                 shape_text, variable_size, base_name, expand, parameter_problem, stop_problems,
                                 value_problems)


@dataclass
class Checking:
    """One description being checked: where it came from (for the messages), each unit's variables by name
    (unit -> {name: Variable}), and the problems found so far."""

    where: str
    by_unit: dict
    problems: list = field(default_factory=list)

    def add(self, text: str):
        self.problems.append(f"{self.where}: {text}")

    def var(self, unit, name, causality=None, what="variable"):
        """Unit ``unit``'s variable ``name``, or None with the problem added (missing, or of another causality)."""
        v = self.by_unit[unit].get(name)
        if v is None:
            self.add(f"unit {unit}: no {what} {name!r}")
        elif causality and v.causality != causality:
            self.add(f"unit {unit}: {name} is {v.causality}, expected {causality}")
            return None
        return v


def resolve(desc: SystemDescription, variables: dict, dependencies: dict | None = None) -> ResolvedSystem:
    """Check ``desc`` against ``variables`` (unit -> list of Variable) and order its links.

    ``dependencies``: unit -> {output: [inputs it depends on directly]}. Raises ScenarioError listing
    every problem, each naming the file, the unit and the variable.
    """
    check = Checking(str(desc.path), {u: {v.name: v for v in vs} for u, vs in variables.items()})
    dependencies = dependencies or {}
    parameters = given_parameters(check, desc)
    parameter_rules(check, desc, parameters)
    record_rules(check, desc)
    links, port_pairs, failed = [], [], set()  # failed: units a connection into failed
    for c in desc.connections:
        if c.kind == "signal":
            links += signal_links(check, c, failed)
        else:
            found, pair = port_links(check, desc, c, failed)
            links += found
            port_pairs += [pair] if pair else []
    source_rules(check, desc, links, parameters, failed)
    unit_rules(check, links)
    rate_rules(check, desc, port_pairs)
    ticks, tick = tick_rules(check, desc)
    check.problems += [f"{check.where}: {p}" for p in stop_problems(desc, ticks, tick, desc.stop_time)]
    check.problems += [f"{check.where}: {p}" for p in overlap_problems(desc, check.by_unit, ticks, links, port_pairs)]
    ordered = [] if check.problems else _order(links, dependencies, check.problems, check.where)
    if check.problems:
        raise ScenarioError(check.problems)
    return ResolvedSystem(desc, check.by_unit, ordered, ticks, tick, dependencies, port_pairs, parameters)


def given_parameters(check: Checking, desc: SystemDescription) -> dict:
    """Unit -> what it is given: its own parameters, and [body]'s where it has a parameter of that name. A
    [body] key no unit has is a problem."""
    by_unit, parameters = check.by_unit, {}
    for u in desc.units.values():
        given = dict(u.parameters)
        for p, value in desc.body.items():
            if getattr(by_unit[u.name].get(p), "causality", None) == "parameter":
                given.setdefault(p, value)
        parameters[u.name] = given
    for p in desc.body:
        if not any(getattr(vs.get(p), "causality", None) == "parameter" for vs in by_unit.values()):
            check.add(f"[body]: no unit has a parameter {p!r}")
    return parameters


def parameter_rules(check: Checking, desc: SystemDescription, parameters: dict):
    """Each given value against its variable (a parameter, or an input held at a fixed value): its
    causality, type, shape, declared range and, for a file path, the file; and each unit's activation
    condition names an output."""
    by_unit = check.by_unit
    for u in desc.units.values():
        for p, value in parameters[u.name].items():
            entries = None if p in by_unit[u.name] else expand(by_unit[u.name], p)  # FMI 2 vector by base name
            v = by_unit[u.name][entries[0]] if entries else check.var(u.name, p, what="parameter")
            if v is not None and v.causality == "structuralParameter":
                check.add(f"unit {u.name}: {p} is a structural parameter (it sizes arrays): this master runs the FMU "
                          f"with its model description's value {v.start}; changing it is not supported")
            elif v is not None and v.causality not in ("parameter", "input"):
                check.add(f"unit {u.name}: {p} is {v.causality}, expected parameter or input")
            elif v is not None and (wrong := parameter_problem(v, value, entries or None)):
                check.add(f"unit {u.name}: parameter {p} {wrong}")
            elif v is not None:
                for why in value_problems(v, value, desc.path):
                    check.add(f"unit {u.name}: {why}")
        if u.active_when:
            check.var(u.active_when.unit, u.active_when.variable, "output", "output for active_when")


def record_rules(check: Checking, desc: SystemDescription):
    """Every recorded signal and field names something of its unit."""
    for unit, name in desc.record_signals + desc.record_fields:
        if not expand(check.by_unit[unit], name):
            check.add(f"unit {unit}: nothing named {name!r} to record")


def signal_links(check: Checking, c, failed: set) -> list:
    """The links of one signal connection (an output to an input, entry by entry), or none with the
    problem added; its target joins ``failed`` when a side is missing."""
    by_unit = check.by_unit
    (a, pa), (b, pb) = c.source, c.target
    outs, ins = expand(by_unit[a], pa), expand(by_unit[b], pb)
    if not outs or not ins:
        unit, name, what = (a, pa, "output") if not outs else (b, pb, "input")
        check.add(f"unit {unit}: no {what} {name!r}{did_you_mean(by_unit[unit], name, what)}")
        failed.add(b)
        return []
    wrong = [(u, n, c) for u, names, c in ((a, outs, "output"), (b, ins, "input")) for n in names[:1]
             if by_unit[u][n].causality != c]
    if wrong:
        for u, n, causality in wrong:
            check.add(f"unit {u}: {n} is {by_unit[u][n].causality}, not an {causality}")
        return []
    arrays = [(u, n) for u, names in ((a, outs), (b, ins)) for n in names[:1] if variable_shape(by_unit[u][n])]
    if arrays and (len(outs) != 1 or len(ins) != 1):
        (u, n), = arrays[:1]
        check.add(f"{u}.{n} is an array and the other side is not: an FMI 3 array moves whole, to an array of the "
                  "same shape (build both units for the same FMI version)")
        return []
    if arrays and variable_shape(by_unit[a][outs[0]]) != variable_shape(by_unit[b][ins[0]]):
        check.add(f"{a}.{pa} is {shape_text(by_unit[a][outs[0]])} but {b}.{pb} is "
                  f"{shape_text(by_unit[b][ins[0]])}: an array moves whole, to one of its shape")
        return []
    if len(outs) != len(ins):
        check.add(f"{a}.{pa} has {len(outs)} entries but {b}.{pb} has {len(ins)}")
        return []
    links = []
    for o, i in zip(outs, ins):
        vo, vi = check.var(a, o, "output"), check.var(b, i, "input")
        if vo and vi:
            if vo.type != vi.type:
                check.add(f"{a}.{o} is {vo.type} but {b}.{i} is {vi.type}")
            else:
                links.append(Link(a, vo, b, vi, condition=c.condition))
    return links


def port_links(check: Checking, desc: SystemDescription, c, failed: set) -> tuple[list, tuple | None]:
    """The links of one port connection, both ways, by name under the two prefixes, and its (provider,
    consumer) pair when one side provides a Norton port; ([], None) with the problem added when the two
    sides do not make a port."""
    by_unit = check.by_unit
    (a, pa), (b, pb) = c.source, c.target
    sides = {a: pa, b: pb}
    f_eq0 = {u: expand(by_unit[u], ports.name(p, ports.F_EQ0)) for u, p in sides.items()}
    providers = [u for u, p in sides.items() if f_eq0[u] and by_unit[u][f_eq0[u][0]].causality == "output"]
    if len(providers) == 2:
        check.add(f"{a}.{pa} and {b}.{pb} are both providers (both output {pa}.f_eq0)")
        return [], None
    pair = (providers[0], b if providers[0] == a else a) if providers else None
    sizes = {u: sum(variable_size(by_unit[u][n]) for n in f_eq0[u]) for u, p in sides.items()}
    if 0 in sizes.values() and len(set(sizes.values())) > 1:
        norton, plain = (a, b) if sizes[a] else (b, a)
        check.add(f"{norton}.{sides[norton]} is a Norton port (it has f_eq0) but {plain}.{sides[plain]} is not")
        return [], pair
    if len(set(sizes.values())) > 1:
        check.add(f"port sizes differ: {a}.{pa} has n = {sizes[a]}, {b}.{pb} has n = {sizes[b]}")
        return [], pair
    arrays = {u: any(variable_shape(v) for n, v in by_unit[u].items() if n.startswith(p + ".")) for u, p in sides.items()}
    entries = {u: any(ENTRY_INDEX.match(n) for n in by_unit[u] if n.startswith(p + ".")) for u, p in sides.items()}
    if arrays[a] != arrays[b] and (entries[a] or entries[b]):
        fmi3, fmi2 = (a, b) if arrays[a] else (b, a)
        check.add(f"{fmi3}.{sides[fmi3]} has array variables (FMI 3) but {fmi2}.{sides[fmi2]} has scalar entries "
                  "(FMI 2): a port joins units built for the same FMI version")
        failed.update((a, b))
        return [], pair
    if pair is not None:  # the port's rules (orchestrator.conformance, as `check` applies them) on both sides
        for u, role in ((pair[0], "provider"), (pair[1], "consumer")):
            wrong = check_port(list(by_unit[u].values()), sides[u], role)
            check.problems += [f"{check.where}: unit {u} ({role} of port {sides[u]}): {w}" for w in wrong]
            if wrong:
                failed.add(u)
    links = []
    for src, dst in ((a, b), (b, a)):
        # a condition holds back what the provider offers; what the consumer returns always moves
        condition = c.condition if not providers or providers[0] == src else None
        links += _port_direction(check, desc, src, sides[src], dst, sides[dst], condition)
    return links, pair


def _port_direction(check: Checking, desc: SystemDescription, src, ps, dst, pd, condition) -> list:
    """The links from ``src``'s port ``ps`` into ``dst``'s port ``pd``: each of dst's inputs there from src's
    output of the same name, except optional and pipelined quantities that are not offered."""
    by_unit = check.by_unit
    outs = {n[len(ps) + 1:]: v for n, v in by_unit[src].items() if n.startswith(ps + ".") and v.causality == "output"}
    ins = {n[len(pd) + 1:]: v for n, v in by_unit[dst].items() if n.startswith(pd + ".") and v.causality == "input"}
    overlapped = desc.units[src].overlap
    links = []
    for rest, vi in ins.items():
        vo = outs.get(rest)
        if base_name(rest) in ports.PIPELINED and not (overlapped and vo is not None):
            continue  # the consumer takes the provider's equivalents as they come
        if vo is None and base_name(rest) in ports.OPTIONAL_INPUTS:
            continue  # the other side does not give it: the input keeps its start value
        if vo is None:
            check.add(f"unit {dst}: input {pd}.{rest} has no matching output {ps}.{rest} in {src}")
        elif vo.type != vi.type:
            check.add(f"{src}.{ps}.{rest} is {vo.type} but {dst}.{pd}.{rest} is {vi.type}")
        elif variable_shape(vo) != variable_shape(vi):
            check.add(f"{src}.{ps}.{rest} is {shape_text(vo)} but {dst}.{pd}.{rest} is {shape_text(vi)}")
        else:
            # a port's impedance changes only with its version, and the version itself needs moving only
            # when it changes
            is_z = base_name(rest) in ports.WITH_THE_VERSION
            gate = by_unit[src].get(f"{ps}.version") if is_z or rest == "version" else None
            links.append(Link(src, vo, dst, vi, gate, condition))
    return links


def rate_rules(check: Checking, desc: SystemDescription, port_pairs: list):
    """A Norton port's consumer is its faster side: it steps within the provider's interval, whose
    equivalent it is given for the whole of it (a fine step of 1 s under a 10 ms coarse step passed every
    check and failed at t = 0)."""
    for provider, consumer in port_pairs:
        hp, hc = desc.units[provider].step, desc.units[consumer].step
        if hc > hp * (1 + 1e-9):
            check.add(f"unit {consumer} steps {hc:g} s, more than {provider}'s {hp:g} s: the consumer of a Norton port "
                      f"(here {consumer}) steps at least as often as its provider")


def unit_rules(check: Checking, links: list):
    """Across every link, the units both sides declare agree: a force in mN into an input in N, or a
    position in mm into one in m, would pass as a number a thousand times off. One problem per pair of
    quantities (an FMI 2 port's entries share their quantity's units). A side that declares none is not
    compared: nothing says it is wrong."""
    said = set()
    for link in links:
        out, into = _unit_text(link.output.unit), _unit_text(link.input.unit)
        if out is None or into is None or out == into:
            continue
        key = (link.source, base_name(link.output.name), link.target, base_name(link.input.name))
        if key not in said:
            said.add(key)
            check.add(f"{link.source}.{base_name(link.output.name)} is in {out} but {link.target}."
                      f"{base_name(link.input.name)} takes {into}: the units differ (convert one side, or declare "
                      "the same unit)")


def _unit_text(unit) -> str | None:
    """A declared unit compared as written, spaces aside; none, "1" or "-" (dimensionless) is no unit."""
    text = " ".join(str(unit).split()) if unit else ""
    return None if text in ("", "1", "-") else text


def source_rules(check: Checking, desc: SystemDescription, links: list, parameters: dict, failed: set):
    """Every input has a source (a link, or a fixed value in parameters); several only when their units
    are never active together. A unit in ``failed`` is not told of its unconnected inputs: they follow
    from the problem already named. A connection's activation condition names an output."""
    for c in desc.connections:
        if c.condition:
            check.var(c.condition.unit, c.condition.variable, "output", "output for active_when")
    sources = {}
    for link in links:
        sources.setdefault((link.target, link.input.name), []).append(link)
    for unit, names in check.by_unit.items():
        unconnected = {}  # base name -> its entries not connected
        clashing = {}  # (base name, its sources) -> its entries with sources that can be active together
        for name, v in names.items():
            if v.causality != "input":
                continue
            src = sources.get((unit, name), [])
            if not src and base_name(name).rpartition(".")[2] in ports.OPTIONAL_INPUTS.union(ports.PIPELINED):
                continue  # an optional port quantity (a tool port given fixed values, or a consumer without it)
            if not src and name not in parameters[unit] and base_name(name) not in parameters[unit]:
                # (a fixed value counts as a source; an FMI 2 vector may be given by its base name)
                unconnected.setdefault(base_name(name), []).append(name)
            elif len(src) > 1 and not all(_exclusive(desc, x, y) for i, x in enumerate(src) for y in src[i + 1:]):
                clashing.setdefault((base_name(name), ", ".join(x.source for x in src)), []).append(name)
        for (base, units), entries in clashing.items():
            check.add(f"unit {unit}: input {entries_named(base, entries)} has two sources ({units}) that can be active "
                      "together")
        if unit in failed:
            continue
        for base, entries in unconnected.items():
            check.add(f"unit {unit}: input {entries_named(base, entries)} is not connected (connect it, or give it a value "
                      "under parameters)")


def tick_rules(check: Checking, desc: SystemDescription) -> tuple[dict, Fraction]:
    """(unit -> its step in base ticks, the base tick): steps on a common integer tick, resolved to 1 ns (a
    step or tick below that is refused, not divided by)."""
    steps = {u.name: Fraction(u.step).limit_denominator(10**9) for u in desc.units.values() if u.step}
    for u, s in list(steps.items()):
        if s <= 0:
            check.add(f"unit {u}: step {desc.units[u].step} s is below the master's 1 ns resolution")
            del steps[u]
    tick = Fraction(desc.base_tick).limit_denominator(10**9) if desc.base_tick else (min(steps.values()) if steps
                                                                                       else Fraction(1))
    if tick <= 0:
        check.add(f"base_tick {desc.base_tick} s is below the master's 1 ns resolution")
        tick = Fraction(1)
    ticks = {}
    for u, s in steps.items():
        ratio = s / tick
        if ratio > 10**12:
            check.add(f"unit {u}: step {float(s)} s is more than 1e12 base ticks of {float(tick)} s")
            ticks[u] = 1
            continue
        if abs(ratio - round(ratio)) > 1e-9 * max(1, ratio) or round(ratio) < 1:
            check.add(f"unit {u}: step {float(s)} s is not a whole multiple of the base tick {float(tick)} s")
        ticks[u] = max(1, int(round(ratio)))
    return ticks, tick


def _exclusive(desc: SystemDescription, a: Link, b: Link) -> bool:
    """Whether links ``a`` and ``b`` never move together: their conditions (the connection's, else its
    source unit's activation) read one variable and never hold together."""
    ca = a.condition or desc.units[a.source].active_when
    cb = b.condition or desc.units[b.source].active_when
    return bool(ca and cb and ca.excludes(cb))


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
        wait = by_unit[u.name].get(ports.OVERLAP_WAIT)
        if wait is None or wait.causality != "output" or wait.type != "Integer":
            out.append(f"unit {u.name}: overlap = true, but it has no Integer output {ports.OVERLAP_WAIT} (1 when its next "
                       "step must be waited for): its FMU cannot say when stepping it alongside the others is exact")
        # each of its Norton ports that offers the pipelining quantities must carry them all (a port that
        # offers none, the coarse mesh's tool port, serves only while the unit's overlap.wait is 1)
        for provider, consumer in port_pairs:
            if provider != u.name:
                continue
            moved = {base_name(x.output.name): x for x in links if x.source == provider and x.target == consumer}
            for port in sorted({n.rpartition(".")[0] for n in moved if ports.quantity_of(n) == ports.F_EQ0}):
                offered = any(expand(by_unit[provider], f"{port}.{q}") for q in ports.PIPELINED)
                missing = sorted(q for q in ports.PIPELINED if f"{port}.{q}" not in moved)
                if not offered and moved[ports.name(port, ports.F_EQ0)].condition is not None:
                    continue  # serves only sometimes: the unit waits then (its overlap.wait)
                if offered and missing:
                    out.append(f"unit {u.name}: overlap = true, but its port {port} to {consumer} does not carry "
                               f"{', '.join(missing)} ({consumer} has no such inputs: an FMI 2 build has none), so "
                               f"{consumer} could not form the port's equivalents itself")
                elif not offered:
                    out.append(f"unit {u.name}: overlap = true, but it offers no pipelining data on its port {port} "
                               f"({', '.join(sorted(ports.PIPELINED))}; an FMI 2 build has none)")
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
