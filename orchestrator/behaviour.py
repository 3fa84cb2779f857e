"""``norton-cosim check --behaviour``: a unit run briefly against reference partners on one port, and the
port rules its behaviour breaks (docs/ports.md, "Checking a unit"), one line each.

The interface check (orchestrator.conformance) says whether a unit has the port's variables; this says
whether it uses them as the contract says:

- a consumer of the tool port (a haptic device) runs as the device of a palpation system on the paper's
  body (the default build's CoarseMesh and FineMesh) for ``seconds``; its recorded force and position are
  held against the body's normal; then, alone, it steps twice from one saved state, and its force must be
  affine in f_eq and follow Z;
- a provider of the tool port with no region port (a body) is pressed 5 mm by the default build's device
  from 3 mm above its tool.x; its Z must stay symmetric positive definite, change only with its version,
  and resist the press, and the body must never give back more energy than it was given; then, alone, it
  steps twice from one saved state;
- a unit with a region port takes its seat in the palpation system (orchestrator.seats), where the region
  port's rules are read as it runs, and its tool port's as above.

What is not checked is said, not passed.
"""

import contextlib
import re
import shutil
import tempfile
from pathlib import Path

import numpy as np

import ports
from orchestrator.errors import ScenarioError, SimulationError
from orchestrator.findings import ENERGY, FAIL, PASS, SKIP, Finding, energy_finding  # noqa: F401 (re-exported)
from orchestrator.seats import DUT, PARTNERS, unit_entry  # the checked unit's name; the body's FMUs

# what a provider of the tool port is held to, recorded (provider_rules)
PROVIDER_SIGNALS = [f"{DUT}.tool.Z", f"{DUT}.tool.version", f"{DUT}.tool.v", f"{DUT}.tool.f", "device.rendered_force",
                    "device.contact"]


def _system(fmu: Path, partners: Path, seconds: float, parameters: dict) -> str:
    """A palpation system with ``fmu`` as its device (its ``parameters`` given): the paper's body, the unit
    pressing where it will."""
    from orchestrator.seats import palpation

    signals = [f"{DUT}.tool.f", f"{DUT}.tool.position", "fine0.tool.normal", "fine1.tool.normal", "coarse.tool.normal"]
    return palpation("device", fmu, partners, seconds, parameters, None, signals)


def _provider_system(fmu: Path, partners: Path, seconds: float, parameters: dict, start) -> str:
    """``fmu`` offering the tool port to the default build's device, which presses 5 mm from ``start``."""
    import tomli_w

    device = {"operator.preset": "press", "operator.start": [float(x) for x in start], "operator.depth": 0.005}
    units = {DUT: unit_entry(fmu, 0.001, parameters),
             "device": unit_entry(Path(partners) / "HapticDevice.fmu", 0.00025, device)}
    return tomli_w.dumps({"stop_time": seconds, "output_interval": 0.001, "units": units,
                          "connections": [{"ports": [f"{DUT}.tool", "device.tool"]}],
                          "record": {"signals": PROVIDER_SIGNALS, "fields": []}})


def provider_rules(signals: dict) -> list[Finding]:
    """Z symmetric positive definite and moving only with the version, and a press resisted."""
    Z = np.stack([np.column_stack([signals[f"{DUT}.tool.Z[{i},{j}]"] for j in (1, 2, 3)]) for i in (1, 2, 3)], axis=1)
    version = signals[f"{DUT}.tool.version"]
    findings = []
    finite = np.all(np.isfinite(Z))
    findings.append(Finding("finite outputs", PASS if finite else FAIL,
                            "tool.Z stays finite" if finite else "tool.Z is NaN or infinite in the recorded rows"))
    scale = np.abs(Z).max(axis=(1, 2)) + 1e-300
    asymmetric = np.abs(Z - np.transpose(Z, (0, 2, 1))).max(axis=(1, 2)) > 1e-9 * scale
    low = np.array([np.linalg.eigvalsh(0.5 * (z + z.T))[0] if np.all(np.isfinite(z)) else np.nan for z in Z])
    bad = asymmetric | ~(low > 1e-12 * scale)
    findings.append(Finding("Z symmetric positive definite", FAIL if bad.any() else PASS,
                            f"tool.Z is not symmetric positive definite in {int(bad.sum())} of {len(Z)} rows: the "
                            "body seen from the port must be a damper (docs/ports.md, 'A provider's duties')"
                            if bad.any() else f"in all {len(Z)} rows"))
    changed = np.abs(np.diff(Z, axis=0)).max(axis=(1, 2)) > 1e-12 * scale[1:]
    silent = changed & (np.diff(version) == 0)
    findings.append(Finding("the version rule", FAIL if silent.any() else PASS,
                            f"tool.Z changed without tool.version changing {int(silent.sum())} times: a consumer "
                            "takes Z only with a new version (docs/ports.md, 'The version rule')" if silent.any() else
                            f"tool.Z changed only with tool.version ({int(changed.sum())} changes)"))
    force = signals["device.rendered_force[3]"]
    pushed = np.nanmax(np.abs(force)) if np.isfinite(force).any() else 0.0
    findings.append(Finding("a press is resisted", PASS if pushed > 1e-4 else FAIL,
                            f"the device, pressing in, feels up to {pushed * 1e3:.3g} mN" if pushed > 1e-4 else
                            "the device pressed into it and felt no force: the body does not push back"))
    return findings + [energy_rule(signals)]


def energy_rule(signals: dict) -> Finding:
    """A body at rest at t = 0 gives back at most what it was given: the work of the device's force on the
    body's contact-point velocity, summed over the intervals (each row: the force of the interval ending
    there, tool.f, and the body's velocity at that end, tool.v), never falls below zero beyond rounding."""
    if f"{DUT}.tool.v[1]" not in signals:
        return Finding(ENERGY, SKIP, "the unit does not publish tool.v")
    t = signals["time"]
    power = np.einsum("ij,ij->i", _vector(signals, f"{DUT}.tool.f"), _vector(signals, f"{DUT}.tool.v"))
    taken = np.cumsum(np.diff(t, prepend=t[0]) * power)  # J the body has taken in by each row
    if not np.isfinite(taken).all():
        return Finding(ENERGY, FAIL, "the energy through the port is not finite")
    return energy_finding(float(taken.min()), float(max(taken.max(), 0.0)), float(t[int(np.argmin(taken))]),
                          "the body")


def _start_above(fmu: Path, parameters: dict) -> list:
    """3 mm above where the unit's tool.x is before any step (its surface under the tool)."""
    with _opened(fmu, parameters) as slave:
        slave.configure(0.0)
        slave.setup(0.0)
        x = np.asarray(slave.get([ports.tool(ports.X)])[ports.tool(ports.X)], dtype=float).ravel()
    return [float(x[0]), float(x[1]), float(x[2]) + 0.003]


def _signals(folder: Path) -> dict:
    """A run's signals.csv by column name."""
    from orchestrator.recorders import read_signals

    header, values = read_signals(folder / "signals.csv")
    return {name: values[:, i] for i, name in enumerate(header)}


def _vector(signals, name):
    return np.column_stack([signals[f"{name}[{i}]"] for i in (1, 2, 3)])


def consumer_rules(signals: dict) -> list[Finding]:
    """The force's sign and the position's motion, from a run's signals (``_signals``)."""
    f, position = _vector(signals, f"{DUT}.tool.f"), _vector(signals, f"{DUT}.tool.position")
    active = signals["coarse.active_region"]
    normals = {k: _vector(signals, f"{unit}.tool.normal") for k, unit in ((0, "fine0"), (1, "fine1"), (-1, "coarse"))}
    normal = np.array([normals.get(int(a), normals[-1])[i] for i, a in enumerate(active)])
    findings = []
    finite = np.all(np.isfinite(f)) and np.all(np.isfinite(position))
    findings.append(Finding("finite outputs", PASS if finite else FAIL,
                            "tool.f and tool.position stay finite" if finite else
                            "tool.f or tool.position is NaN or infinite in the recorded rows"))
    size = np.linalg.norm(f, axis=1)
    contact = np.isfinite(size) & (size > 1e-6)
    if not contact.any():
        findings.append(Finding("force sign", SKIP, "the unit never pressed (tool.f stayed zero): does it touch the "
                                "body with its default parameters? The sign rule needs a press"))
    else:
        along = np.einsum("ij,ij->i", f[contact], normal[contact])
        out = along > 1e-9 * size[contact]
        findings.append(Finding("force sign", FAIL if out.any() else PASS,
                                f"tool.f pushes the body out (along its outward normal) in {int(out.sum())} of "
                                f"{int(contact.sum())} rows in contact: tool.f is the force of the tool on the body, "
                                "opposite to the normal when pressing (docs/ports.md, 'Signs')" if out.any() else
                                f"tool.f presses into the body in all {int(contact.sum())} rows in contact"))
    moved = np.nanmax(np.ptp(position, axis=0)) > 0
    varied = np.nanmax(np.ptp(np.where(np.isfinite(f), f, 0.0), axis=0)) > 0
    if moved:
        findings.append(Finding("tool.position moves", PASS, "tool.position follows the tool tip"))
    elif varied:
        findings.append(Finding("tool.position moves", FAIL, "tool.f changes but tool.position never does: the body "
                                "picks its contact point and its region from tool.position, the tool tip at the "
                                "unit's last step (docs/ports.md, 'The tool port adds')"))
    else:
        findings.append(Finding("tool.position moves", SKIP, "neither tool.f nor tool.position changed"))
    return findings


def _offers_state(fmu: Path) -> bool:
    from orchestrator.fmi import model_description

    md = model_description(fmu)
    return bool(getattr(md.coSimulation, "canGetAndSetFMUstate", False)) if md.coSimulation else False  # (fmpy's spelling)


def _alone(slave, role: str):
    """The unit set up alone under fixed tool-port inputs (a device: the body's point 1 mm above its tip, so
    that it presses; a body: pushed down by 50 mN) and stepped 20 times: (its step, the outputs compared,
    the inputs given, the time reached)."""
    slave.configure(0.0)
    slave.setup(0.0)
    q = ports.tool
    if role == "provider":
        h, inputs = 0.001, {q(ports.F): [0.0, 0.0, -0.05]}
        names = [q(n) for n in (ports.U, ports.V, ports.X, ports.F_EQ1) if _has(slave, q(n))]
    else:
        h = 0.00025
        inputs = {q(ports.Z): [0.07, 0, 0, 0, 0.07, 0, 0, 0, 0.07], q(ports.F_EQ0): [0.0] * 3,
                  q(ports.F_EQ1): [0.0] * 3, q(ports.T0): 0.0, q(ports.H): 0.001, q(ports.VERSION): 1,
                  q(ports.NORMAL): [0.0, 0.0, 1.0]}
        if _has(slave, "tool.position") and _has(slave, "tool.x"):  # the body's point 1 mm above the tip
            tip = np.asarray(slave.get(["tool.position"])["tool.position"], dtype=float).ravel()
            inputs["tool.x"] = (tip + [0.0, 0.0, 1e-3]).tolist()
        names = [n for n in ("tool.f", "tool.position") if _has(slave, n)]
    inputs = {k: v for k, v in inputs.items() if _has(slave, k)}
    slave.set(inputs)
    t = 0.0
    for _ in range(20):
        slave.do_step(t, h)
        t += h
    return h, names, inputs, t


@contextlib.contextmanager
def _opened(fmu: Path, parameters):
    """The unit as an FmuSlave, terminated afterwards whatever happened."""
    from orchestrator.fmi import FmuSlave

    slave = FmuSlave(fmu, "unit", parameters or None)
    try:
        yield slave
    finally:
        try:
            slave.terminate()
        except Exception:
            pass


def _rule_alone(rule: str, fmu: Path, parameters, role: str, check) -> Finding:
    """``check(slave, h, names, inputs, t)`` -> Finding on the unit set up alone (``_alone``) from a saved
    state; not checked for a unit that does not offer its state; a unit that fails fails the rule."""
    if not _offers_state(fmu):
        return Finding(rule, SKIP, "the unit does not offer its state (canGetAndSetFMUState)")
    try:
        with _opened(fmu, parameters) as slave:
            return check(slave, *_alone(slave, role))
    except Exception as exc:  # an FMU that fails here fails the rule, with its own words
        return Finding(rule, FAIL, f"{type(exc).__name__}: {exc}")


def save_restore_rule(fmu: Path, parameters: dict | None = None, role: str = "consumer", steps: int = 20) -> Finding:
    """The unit alone (``_alone``): a state saved, the same steps taken twice from it."""
    def check(slave, h, names, inputs, t):
        state = slave.save()
        runs = []
        for _ in range(2):
            slave.restore(state)
            for k in range(steps):
                slave.do_step(t + k * h, h)
            runs.append(slave.get(names))
        same = all(np.array_equal(np.asarray(runs[0][n], dtype=float), np.asarray(runs[1][n], dtype=float),
                                  equal_nan=True) for n in names)
        return Finding("save and restore", PASS if same else FAIL,
                       "the same steps from one saved state give the same outputs" if same else
                       "the same steps from one saved state gave different outputs: its state is not all saved")
    return _rule_alone("save and restore", fmu, parameters, role, check)


def _forces_after(fmu: Path, parameters, changes: list[dict], restores: bool = False) -> list | None:
    """For each of ``changes`` (inputs -> values, given to a device set up alone and pressing, ``_alone``),
    tool.f after one more step; None when the device lacks one of the inputs or tool.f. ``restores``: the
    device's saved state is known to be whole (its save and restore rule passed), so one instance serves,
    put back to its saved state before each change; else each change gets an instance of its own, set up
    afresh (a device whose state is not all saved would otherwise fail these rules too)."""
    q = ports.tool

    def set_up(slave):
        h, names, inputs, t = _alone(slave, "consumer")
        return (h, t) if all(n in inputs for c in changes for n in c) and q(ports.F) in names else None

    def step_with(slave, change, h, t):
        slave.set(change)
        slave.do_step(t, h)
        return np.asarray(slave.get([q(ports.F)])[q(ports.F)], dtype=float).ravel()

    if restores:
        with _opened(fmu, parameters) as slave:
            ready = set_up(slave)
            if ready is None:
                return None
            state, forces = slave.save(), []
            for change in changes:
                slave.restore(state)
                forces.append(step_with(slave, change, *ready))
            return forces
    forces = []
    for change in changes:
        with _opened(fmu, parameters) as slave:
            ready = set_up(slave)
            if ready is None:
                return None
            forces.append(step_with(slave, change, *ready))
    return forces


def response_rule(fmu: Path, parameters: dict | None = None, shift: float = -1e-3, restores: bool = False) -> Finding:
    """A device alone, pressing: one more step with f_eq0 and f_eq1 shifted by 0, 1 and 2 times ``shift`` N
    along the normal (into the body: the contact stays closed). Its force must move, by equal amounts: in
    contact the force law makes it affine in the equivalent force (docs/ports.md, "The force law")."""
    q, rule = ports.tool, "response to f_eq"
    try:
        forces = _forces_after(fmu, parameters, [{q(ports.F_EQ0): [0.0, 0.0, k * shift], q(ports.F_EQ1): [0.0, 0.0, k * shift]}
                                                 for k in range(3)], restores)
    except Exception as exc:  # an FMU that fails here fails the rule, with its own words
        return Finding(rule, FAIL, f"{type(exc).__name__}: {exc}")
    if forces is None:
        return Finding(rule, SKIP, "the unit has no tool.f_eq0 input or no tool.f output")
    first, second = forces[1] - forces[0], forces[2] - 2 * forces[1] + forces[0]
    if not np.linalg.norm(forces[0]) > 0:
        return Finding(rule, SKIP, "the unit did not press alone, 1 mm into the body's point")
    if not np.linalg.norm(first) > 1e-3 * abs(shift):
        return Finding(rule, FAIL, f"tool.f did not move when f_eq moved by {abs(shift) * 1e3:g} mN: the force is not "
                       "solved against the equivalent (docs/ports.md, 'The force law')")
    if np.linalg.norm(second) > 1e-6 * np.linalg.norm(first):
        return Finding(rule, FAIL, "tool.f moved by unequal amounts for equal moves of f_eq: it is not affine in the "
                       f"equivalent force (docs/ports.md, 'The force law'; {[f.tolist() for f in forces]})")
    return Finding(rule, PASS, f"tool.f moves by {np.linalg.norm(first) * 1e3:.3g} mN per {abs(shift) * 1e3:g} mN of "
                   "f_eq, the same each time")


def impedance_rule(fmu: Path, parameters: dict | None = None, scale: float = 1.5, restores: bool = False) -> Finding:
    """A device alone, pressing: one more step with a new tool.version and its Z as it was, or ``scale``
    times stiffer (the version rule: a consumer takes Z with a new version). Its force must change with Z:
    a device that keeps its first Z renders a body that no longer exists."""
    q, rule = ports.tool, "response to Z"
    # (_alone gives Z = 0.07 I with version 1; both steps come with version 2, so that only Z differs)
    try:
        forces = _forces_after(fmu, parameters, [{q(ports.Z): [z, 0, 0, 0, z, 0, 0, 0, z], q(ports.VERSION): 2}
                                                 for z in (0.07, 0.07 * scale)], restores)
    except Exception as exc:  # an FMU that fails here fails the rule, with its own words
        return Finding(rule, FAIL, f"{type(exc).__name__}: {exc}")
    if forces is None:
        return Finding(rule, SKIP, "the unit has no tool.Z or tool.version input or no tool.f output")
    if not np.linalg.norm(forces[0]) > 0:
        return Finding(rule, SKIP, "the unit did not press alone, 1 mm into the body's point")
    moved = np.linalg.norm(forces[1] - forces[0])
    if not moved > 1e-6 * np.linalg.norm(forces[0]):
        return Finding(rule, FAIL, f"tool.f did not change when Z became {scale:g} times stiffer with a new tool.version: "
                       "take Z whenever the version changes (docs/ports.md, 'The version rule')")
    return Finding(rule, PASS, f"tool.f changes by {moved * 1e3:.3g} mN when Z becomes {scale:g} times stiffer")


def _alone_rules(fmu: Path, parameters) -> list[Finding]:
    """The rules a device is held to alone: save and restore, the response to f_eq and to Z (from one saved
    state when the first passed, else from fresh instances)."""
    saved = save_restore_rule(fmu, parameters)
    restores = saved.status == PASS
    return [saved, response_rule(fmu, parameters, restores=restores), impedance_rule(fmu, parameters, restores=restores)]


def _has(slave, name) -> bool:
    try:
        slave.vr(name)
        return True
    except Exception:
        return False


def _seat(fmu, port: str, role: str) -> str:
    from orchestrator.fmi import read_variables
    from orchestrator.seats import seat_of

    return seat_of({v.name: v.causality for v in read_variables(fmu)}, port, role)


def against(fmu, port: str, role: str) -> str:
    """What the unit runs against, for the report's first line."""
    return {"device": "the paper's body", "alone": "the default build's device"}.get(
        _seat(fmu, port, role), "the paper's palpation system, in its seat")


def check_behaviour(fmu, port: str, role: str, partners, seconds: float = 1.0, parameters=None) -> list[Finding]:
    """The findings for ``fmu`` in ``role`` on ``port``, its ``parameters`` (name -> value) given;
    ``partners``: the folder of the default build's FMUs."""
    parameters = dict(parameters or {})
    fmu, partners = Path(fmu).resolve(), Path(partners).resolve()
    if port not in ("tool", "region") or role not in ("consumer", "provider"):
        return [Finding(f"{port} port, {role}", SKIP, "the behavioural check covers the tool port and the region port, "
                        "as consumer or provider; the interface check (norton-cosim check) covers every port and role")]
    seat = _seat(fmu, port, role)
    if port == "region" and seat != {"consumer": "fine0", "provider": "coarse"}[role]:
        return [Finding(f"region port, {role}", FAIL, f"the unit has no region port as {role} (it takes "
                        f"{ports.region(ports.Z if role == 'consumer' else ports.F)}): see norton-cosim check")]
    needed = {"device": PARTNERS, "alone": ("HapticDevice",)}.get(seat, PARTNERS + ("HapticDevice",))
    missing = [name for name in needed if not (partners / f"{name}.fmu").is_file()]
    if missing:
        raise ScenarioError([f"the reference partners {', '.join(missing)} are not in {partners}: build them with "
                             "`norton-cosim build` (or give --partners DIR)"])
    scratch = Path(tempfile.mkdtemp(prefix="norton_behaviour_"))
    try:
        if seat in ("fine0", "coarse"):
            return _seated(fmu, partners, seconds, parameters, seat, port, scratch)
        system = scratch / "behaviour.toml"
        if seat == "alone":
            system.write_text(_provider_system(fmu, partners, seconds, parameters, _start_above(fmu, parameters)))
        else:
            system.write_text(_system(fmu, partners, seconds, parameters))
        folder = _run(system, scratch)
        if isinstance(folder, Finding):
            return [folder] + (_alone_rules(fmu, parameters) if role == "consumer" else [])
        if seat == "alone":
            return provider_rules(_signals(folder)) + [save_restore_rule(fmu, parameters, "provider")]
        return consumer_rules(_signals(folder)) + _alone_rules(fmu, parameters) + [
            Finding(ENERGY, SKIP, "not judged for a device: its operator puts energy in by design, and "
                    "nothing at the port tells that work from energy the device makes (docs/ports.md, 'Checking a "
                    "unit'); on the wall clock the master's passivity guard keeps the port passive")]
    finally:
        shutil.rmtree(scratch, ignore_errors=True)


def _run(system: Path, scratch: Path, attach=None):
    """The run folder of ``system``, or the Finding that says how it failed."""
    from orchestrator.run import run_system

    try:
        return run_system(system, out=scratch / "run", progress=False, attach=attach)
    except SimulationError as exc:
        said = re.sub(r" \(results up to then in [^)]*\)", "", str(exc))  # (a folder deleted below)
        rule = "finite outputs" if re.search(r"\bnan\b|\binf|finite", said, re.I) else "runs against the paper's body"
        return Finding(rule, FAIL, said.splitlines()[0] if said else type(exc).__name__)


def _seated(fmu: Path, partners: Path, seconds: float, parameters: dict, seat: str, port: str, scratch: Path) -> list:
    """A unit with a region port, in its seat of the palpation system (orchestrator.seats), pressed by the
    device 4 mm from 0.5 mm above region 0, or, for a coarse mesh checked on the tool port, where no region
    is."""
    from orchestrator.seats import OVER_NO_REGION, OVER_REGION_0, RegionWatch, palpation

    spot = OVER_NO_REGION if (seat, port) == ("coarse", "tool") else OVER_REGION_0
    device = {"operator.preset": "press", "operator.start": spot, "operator.depth": 0.004}
    system = scratch / "behaviour.toml"
    system.write_text(palpation(seat, fmu, partners, seconds, parameters, device,
                                PROVIDER_SIGNALS if port == "tool" else ()))
    provider, consumer = ("coarse", DUT) if seat == "fine0" else (DUT, "fine0")
    watches = []

    def attach(desc, resolved, slaves, pacer, folder):
        watches.append(RegionWatch(resolved, slaves, provider, consumer, DUT, seconds))
        return watches

    folder = _run(system, scratch, attach)
    if isinstance(folder, Finding):
        return [folder]
    watched = watches[0].findings()
    if port == "region":
        return watched
    signals = _signals(folder)  # the tool port's rows where the unit renders the contact
    renders = signals["coarse.active_region"] == 0 if seat == "fine0" else signals[f"{DUT}.active_region"] == -1
    return provider_rules({k: v[renders] for k, v in signals.items()}) + watched[-1:]
