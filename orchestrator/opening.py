"""Opening a system description: read and resolve it against its FMUs, check the units before t = 0,
and the warnings a run gives before it starts (stale builds, inconsistent bodies, the operator's path)."""

import ports
from orchestrator.description import load_description
from orchestrator.errors import CosimError, ScenarioError, SimulationError
from orchestrator.fmi import FmuSlave, binary_problem, read_dependencies, read_variables, stale_sources, unsupported
from orchestrator.rules import resolve
from orchestrator.system import file_value, stop_problems


def check_system(path):
    """Description and system resolved against its FMUs, nothing instantiated. Raises ScenarioError."""
    desc = load_description(path)
    variables, dependencies, problems = {}, {}, []
    for u in desc.units.values():
        try:
            variables[u.name] = read_variables(u.fmu)
            dependencies[u.name] = read_dependencies(u.fmu)
            why = unsupported(u.fmu) or binary_problem(u.fmu)
            if why:
                problems.append(f"{desc.path}: unit {u.name}: {why}")
        except ScenarioError as exc:  # report every unreadable FMU, not just the first
            problems += [f"{desc.path}: unit {u.name}: {p}" for p in exc.problems]
    if problems:
        raise ScenarioError(problems)
    return desc, resolve(desc, variables, dependencies)


def stale_warnings(desc) -> list[str]:
    """One line per FMU built from sources that have changed since."""
    out = []
    for fmu in dict.fromkeys(u.fmu for u in desc.units.values()):
        changed = stale_sources(fmu)
        if changed:
            units = ", ".join(u.name for u in desc.units.values() if u.fmu == fmu)
            more = f" and {len(changed) - 3} more" if len(changed) > 3 else ""
            out.append(f"{fmu.name} (units {units}) is older than its sources: {', '.join(changed[:3])}{more} changed "
                       "since it was built; rebuild it (`make fmus` or `norton-cosim build`)")
    return out


def start_values(desc, system, unit) -> dict:
    """What a unit is given before t = 0: its parameters and fixed inputs ([body]'s included), a file
    path made absolute from the description's folder, and its own ``step`` parameter (when it has one)
    following the description."""
    values = dict(system.parameters.get(unit, desc.units[unit].parameters))
    for name, value in values.items():
        if getattr(system.variables[unit].get(name), "declared_type", None) == ports.FILE_PATH:
            values[name] = file_value(desc.path, value)
    if "step" in system.variables[unit] and "step" not in values:
        values["step"] = desc.units[unit].step
    return values


def paced_unit(desc, system) -> str:
    """The unit real-time concurrent execution steps on the wall clock: the one at the base tick (the
    haptic device); ScenarioError when that is not one unconditioned unit."""
    fastest = [u for u, k in system.ticks.items() if k == 1]
    if len(fastest) != 1:
        raise ScenarioError([f"{desc.path}: real-time concurrent execution steps one unit on the wall clock, the "
                             f"fastest; {' and '.join(fastest) or 'no unit'} step at the smallest step"])
    if desc.units[fastest[0]].active_when is not None:
        raise ScenarioError([f"{desc.path}: unit {fastest[0]} steps on the wall clock in real-time concurrent "
                             f"execution, so it cannot have active_when"])
    return fastest[0]


def on_the_clock(slaves: dict) -> dict:
    """The units whose worker steps them on the wall clock (name -> PacedSlave)."""
    from orchestrator.paced import PacedSlave

    return {u: s for u, s in slaves.items() if isinstance(s, PacedSlave)}


def open_system(path, stop_time=None, execution=None, real_time=None):
    """Description, resolved system and slaves, configured (parameters set, nothing built yet) and
    checked: a ``stop_time`` that overrides the description's (before any unit is opened), every
    unit's ``parameter_problems`` and every value an FMU refuses are reported as a ScenarioError
    before t = 0. ``execution`` overrides the description's: "concurrent" opens each unit in a worker
    process of its own (orchestrator.workers.WorkerSlave); with ``real_time`` too, the fastest unit's
    worker steps it on the wall clock (orchestrator.paced.PacedSlave). A unit with ``overlap = true``
    is in a worker of its own in every execution."""
    desc, system = check_system(path)
    wrong = stop_problems(desc, system.ticks, system.base_tick, stop_time)
    if wrong:
        raise ScenarioError([f"--stop-time: {p}" for p in wrong])
    kind, paced, execution = FmuSlave, None, execution or desc.execution
    if execution == "concurrent":
        from orchestrator.workers import WorkerSlave as kind
    if execution == "haptic-loop" or (execution == "concurrent" and (desc.real_time if real_time is None else real_time)):
        paced = paced_unit(desc, system)
    slaves = {}
    try:
        for u in desc.units.values():
            if u.name == paced:
                from orchestrator.paced import PacedSlave

                slaves[u.name] = PacedSlave(u.fmu, u.name, start_values(desc, system, u.name))
            elif u.overlap and kind is FmuSlave:  # it steps alongside the others: in a worker of its own
                from orchestrator.workers import WorkerSlave

                slaves[u.name] = WorkerSlave(u.fmu, u.name, start_values(desc, system, u.name))
            else:
                slaves[u.name] = kind(u.fmu, u.name, start_values(desc, system, u.name))
        problems = []
        for name, slave in slaves.items():
            try:
                slave.configure(desc.start_time)
                problems += [f"{desc.path}: unit {name}: {p}" for p in slave.parameter_problems()]
            except SimulationError as exc:  # a value the FMU refused
                problems.append(f"{desc.path}: {exc}")
        problems += reach_problems(desc, system, slaves) if not problems else []
        if problems:
            raise ScenarioError(problems)
    except CosimError:
        for s in slaves.values():
            s.terminate()
        raise
    return desc, system, slaves


def reach_problems(desc, system, slaves) -> list[str]:
    """An operator's path (a unit's ports.PATH_BOX) farther from the body (a unit's ports.BODY_BOX) than the
    body's own size, or below its bottom (through its whole thickness, into what holds it): a path written
    in another unit, or for another body. One line each, naming both units."""
    import numpy as np

    def boxes(name):
        out = {}
        for unit, slave in slaves.items():
            if name not in system.variables.get(unit, {}):
                continue
            values = np.asarray(slave.get([name])[name], dtype=float).ravel()
            if values.size == 6 and np.all(np.isfinite(values)):
                out[unit] = (values[:3], values[3:])
        return out

    bodies, paths = boxes(ports.BODY_BOX), boxes(ports.PATH_BOX)
    problems = []
    for unit, (lo, hi) in paths.items():
        for body, (b_lo, b_hi) in bodies.items():
            size = float(np.max(b_hi - b_lo))
            gap = float(np.linalg.norm(np.maximum(0.0, np.maximum(b_lo - hi, lo - b_hi))))
            where = f"the operator's path ({_box(lo, hi)})"
            if gap > size:
                problems.append(f"{desc.path}: unit {unit}: {where} stays {gap:.3g} m from the body of unit {body} "
                                f"({_box(b_lo, b_hi)}), farther than the body's size ({size:.3g} m): positions are "
                                "in m (5 mm is 0.005), and operator.start is where the tool starts")
            elif lo[2] < b_lo[2]:
                problems.append(f"{desc.path}: unit {unit}: {where} goes down to z = {lo[2]:.4g} m, below the bottom "
                                f"of the body of unit {body} (z = {b_lo[2]:.4g} m), through its whole thickness: "
                                "operator.depth is in m (5 mm is 0.005)")
    return problems


def _box(lo, hi) -> str:
    return " to ".join("(" + ", ".join(f"{x:.4g}" for x in corner) + ") m" for corner in (lo, hi))


def check_units(path):
    """``run --check-only``: the description checked against its FMUs, and each unit instantiated with
    its parameters and asked what is wrong with them (nothing is built or run). Returns (description,
    resolved system); raises ScenarioError listing every problem."""
    desc, system, slaves = open_system(path)
    for s in slaves.values():
        s.terminate()
    return desc, system


BODY_KEYS = ("E", "nu", "rho", "alpha", "beta")  # the body's material and damping


def consistency_warnings(desc, system) -> list[str]:
    """One line per body parameter (material, damping, and whatever [body] names) that the units which
    have it are given different values of: the coarse and fine meshes would model different bodies."""
    out = []
    for key in dict.fromkeys(BODY_KEYS + tuple(desc.body)):
        values = {}
        for unit, variables in system.variables.items():
            v = variables.get(key)
            if v is None or v.causality != "parameter":
                continue
            given = system.parameters.get(unit, {}).get(key, v.start)
            try:
                values[unit] = float(given)
            except (TypeError, ValueError):
                continue
        if len(set(values.values())) > 1:
            listed = ", ".join(f"{u} {x:g}" for u, x in values.items())
            out.append(f"the units model different bodies: {key} is {listed}; give it once under [body]")
    return out


def operator_warnings(desc, system) -> list[str]:
    """One line per unit whose hand is to be driven live (operator = "mouse" or "bridge") in a batch run,
    where nothing drives it: its tool would stay where operator.target is, silently."""
    out = []
    for unit in desc.units:
        value = system.parameters.get(unit, desc.units[unit].parameters).get("operator")
        if value in ("mouse", "bridge"):
            out.append(f"unit {unit}: operator = {value!r}, but nothing drives the hand in this run: the tool stays "
                       f"at operator.target; `norton-cosim live` connects the {value}, and operator = \"script\" "
                       "follows operator.preset or operator.csv")
    return out
