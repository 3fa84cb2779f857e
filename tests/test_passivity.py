"""Passivity at the tool port whoever wrote the device (orchestrator/passivity.py): a position-controlled
device written from docs/ports.md alone (examples/units/press_device.py, no operator spring, not telling
the body which equivalent it used) presses the undamped tiny body and holds, its inputs held back 1, 5,
20 and 100 ms, and 5 ms with up to 10 ms of jitter (deterministic delays in simulated time, as a device on
the wall clock sees a late body). Without the guard the body's energy grows hundreds of times and the
force reaches newtons; with it the energy stays at the prompt run's and the force under twice the steady
force."""

import random
import tomllib

import numpy as np
import pytest
import tomli_w

from orchestrator.behaviour import DUT, _system
from orchestrator.opening import open_system
from orchestrator.passivity import HandPassivity, guard_tool_ports
from tests.test_realtime_loop import DelayedInputs, recorded_run

START = [0.01, 0.01, 0.023]  # m: 3 mm above the tiny body's first region; the press goes 6 mm down, 3 mm in


class Jittered(DelayedInputs):
    """Inputs late by ``delay`` plus up to ``jitter`` s, drawn per move, never overtaking an earlier move
    (a newest-wins channel)."""

    def __init__(self, slave, delay: float, jitter: float, seed: int = 20261222):
        super().__init__(slave, delay)
        self.jitter, self.rng, self.last = jitter, random.Random(seed), 0.0

    def setter(self, vtype, refs):
        set_ = self.slave.setter(vtype, refs)

        def later(values):
            self.last = max(self.last, self.now + self.delay + self.rng.uniform(0.0, self.jitter))
            self.queue.append((self.last, set_, list(values)))
        return later


def press_system(press_device, tiny, folder, seconds=1.0):
    text = tomllib.loads(_system(press_device, tiny["CoarseMesh"].parent, seconds, {"start": START}))
    text["body"] = {"alpha": 0.0, "beta": 0.0}  # undamped: what a channel puts in stays
    text["output_interval"] = 0.00025
    text["record"]["signals"] += ["coarse.energy", "fine0.energy", "fine1.energy"]
    path = folder / "press.toml"
    path.write_text(tomli_w.dumps(text))
    return path


def late_run(path, folder, delay=0.0, jitter=0.0, guarded=True, tells=False):
    """The run with the device's inputs late; ``guarded``: its tool ports' providers behind the guard, as
    a run with the device on the wall clock has them; ``tells``: the body is given the device's tool.f_eq
    (and takes its force as a wave). Returns (time, body energy, force down, reports)."""
    desc, system, slaves = open_system(path)
    if not tells:  # a device that does not tell the body which equivalent it used
        system.links = [link for link in system.links if link.input.name != "tool.f_eq"]
    if delay or jitter:
        slaves[DUT] = Jittered(slaves[DUT], delay, jitter) if jitter else DelayedInputs(slaves[DUT], delay)
    guards = guard_tool_ports(system, slaves, {DUT}) if guarded else {}
    header, data = recorded_run(desc, system, slaves, folder)
    energy = sum(np.nan_to_num(data[:, header.index(f"{u}.energy")]) for u in ("coarse", "fine0", "fine1"))
    return data[:, 0], energy, -data[:, header.index(f"{DUT}.tool.f[3]")], {u: g.report() for u, g in guards.items()}


CASES = {"1 ms": (0.001, 0.0), "5 ms": (0.005, 0.0), "20 ms": (0.02, 0.0), "100 ms": (0.1, 0.0),
         "5 ms, jitter 10 ms": (0.005, 0.01)}
TOLD_CASES = ("1 ms", "5 ms, jitter 10 ms")  # telling the body too: where the wave rule alone fell short most


@pytest.fixture(scope="module")
def pressed(press_device, tiny, tmp_path_factory):
    folder = tmp_path_factory.mktemp("passivity")
    path = press_system(press_device, tiny, folder, seconds=0.8)  # the press (0.3 s) and 0.5 s of holding
    runs = {"prompt": late_run(path, folder / "prompt", guarded=False),
            "5 ms unguarded": late_run(path, folder / "control", 0.005, guarded=False)}
    for name, (delay, jitter) in CASES.items():
        for tells in (False, True) if name in TOLD_CASES else (False,):
            runs[name, tells] = late_run(path, folder / f"{name}_{tells}".replace(" ", "_").replace(",", ""), delay,
                                         jitter, tells=tells)
    return runs


def test_without_the_guard_a_late_device_pumps_energy_into_the_body(pressed):
    """The control: 5 ms late, the body not told what the device used (measured: 320 times the prompt
    run's energy and 1.75 N against 56 mN held, 2026-12-22)."""
    t, e0, f0, _ = pressed["prompt"]
    _, e, f, _ = pressed["5 ms unguarded"]
    held = t >= 0.4
    assert e[held].max() > 10 * e0[held].max() and f.max() > 5 * np.median(f0[held])


@pytest.mark.parametrize("case, tells", [(c, False) for c in CASES] + [(c, True) for c in TOLD_CASES],
                         ids=[c for c in CASES] + [f"{c}, telling f_eq" for c in TOLD_CASES])
def test_the_guard_keeps_the_bodys_energy_and_the_force_of_a_late_device(pressed, case, tells):
    """Whether or not the device tells the body which equivalent it used (told, the body takes its force as
    a wave, which alone let this device's energy rise 10% at 1 ms late and double with jitter)."""
    t, e0, f0, _ = pressed["prompt"]
    _, e, f, reports = pressed[case, tells]
    held = t >= 0.4  # the press is over (0.3 s): the tip holds 3 mm in
    steady = np.median(f0[held])
    assert steady > 0.03  # N: it presses
    assert e[held].max() <= 1.02 * e0[held].max(), "the late run's body took in more than the prompt run's"
    assert f.max() <= 2 * steady, (f.max(), steady)
    guard = reports["fine0"]
    assert guard["intervals"] > 700 and guard["active_intervals"] > 0 and guard["dissipated_J"] > 0


def test_the_guard_is_on_the_ports_of_a_device_on_the_clock_only(press_device, tiny, tmp_path):
    """guard_tool_ports wraps the tool port's providers of a device on the wall clock, and with no unit on
    the clock nothing, so a deterministic run is untouched."""
    path = press_system(press_device, tiny, tmp_path)
    _, system, slaves = open_system(path)
    try:
        assert guard_tool_ports(system, dict(slaves), set()) == {}
        guarded = dict(slaves)
        assert sorted(guard_tool_ports(system, guarded, {DUT})) == ["coarse", "fine0", "fine1"]
        assert all(guarded[u].slave is slaves[u] for u in ("coarse", "fine0", "fine1"))
    finally:
        for slave in slaves.values():
            slave.terminate()


def test_a_run_on_the_haptic_loop_guards_the_port_and_says_what_the_guard_did(press_device, tiny, tmp_path, capsys):
    import json

    import orchestrator.run as run

    path = press_system(press_device, tiny, tmp_path, seconds=0.5)
    folder = run.run_system(path, out=tmp_path / "out", progress=False, execution="haptic-loop")
    report = json.loads((folder / "timing.json").read_text())["real_time"]["passivity"]
    assert sorted(report) == ["coarse", "fine0", "fine1"]
    fine0 = report["fine0"]
    assert fine0["intervals"] > 100 and fine0["saturated_intervals"] <= fine0["active_intervals"] <= fine0["intervals"]
    # (how much it had to do depends on how late the data were, that is on the machine's load: the figures
    # of a run are in results/benchmarks/passivity.md's deterministic runs, not asserted here; in a busy
    # suite the data of this undamped body were once late enough to saturate it in 21 of 499 intervals,
    # and a run where it saturates says so)
    warned = "the passivity controller at its tool port needed more than its largest damper" in capsys.readouterr().err
    assert warned == any(r["saturated_intervals"] for r in report.values())
    assert fine0["crossed_J"] > 0 and np.isfinite(fine0["body_work_J"] - fine0["device_work_J"])
    deterministic = run.run_system(path, out=tmp_path / "det", progress=False)
    assert "real_time" not in json.loads((deterministic / "timing.json").read_text())


# --- the hand across the UDP bridge (orchestrator.passivity.HandPassivity) ------------------------------

def _bounce(guard: bool, delay_ms: int, seconds: float = 3.0, dt: float = 1e-3):
    """A hand of 0.2 kg on an arm's spring that pulls it 3 mm into a stiff wall (2 kN/m) which the simulation
    renders a round trip late: the force of each datagram from the hand's position ``delay_ms`` datagrams
    before, held until the next (as a device renders a reply). Returns the hand's energy at the start, its
    largest when clear of the wall, the largest work the simulation ever did on the hand, and the guard."""
    m, arm, rest, wall = 0.2, 20.0, -0.003, 2000.0
    x, v = np.array([0.0, 0.0, 0.004]), np.zeros(3)
    seen = [x.copy()] * (delay_ms + 1)
    hand = HandPassivity() if guard else None
    energy = lambda: 0.5 * m * float(v @ v) + 0.5 * arm * (x[2] - rest) ** 2  # noqa: E731
    start, clear, work, most = energy(), [], 0.0, 0.0
    for n in range(int(seconds / dt)):
        force = np.array([0.0, 0.0, wall * max(0.0, -seen[-1 - delay_ms][2])])
        if hand is not None:
            force = hand.force(n * dt, x, v, force, n * dt)
        before = x.copy()
        v = v + dt * (force + [0.0, 0.0, -arm * (x[2] - rest)]) / m
        x = x + dt * v
        work += float(force @ (x - before))
        most = max(most, work)
        seen.append(x.copy())
        if x[2] > 0:
            clear.append(energy())
    return start, max(clear), most, hand


@pytest.mark.parametrize("delay_ms", [1, 5])
def test_the_bridges_guard_keeps_a_late_stiff_contact_from_giving_the_hand_energy(delay_ms):
    start, clear, work, hand = _bounce(False, delay_ms)
    assert clear > 2 * start and work > start  # the control: the late wall throws the hand harder each time
    start, clear, work, hand = _bounce(True, delay_ms)
    assert clear <= 1.02 * start and work <= 0.02 * start, (clear / start, work / start)
    replies, damped, saturated, taken = hand.report()
    assert replies == 3000 and 0 < damped < replies and taken > 0


def test_the_bridges_guard_leaves_a_force_alone_while_the_hand_gives_and_starts_afresh_with_a_new_run():
    hand = HandPassivity()
    for n in range(50):  # the hand pushes down into a force that pushes up: it does work, nothing to do
        x = [0.0, 0.0, -1e-4 * n]
        assert hand.force(n * 1e-3, x, [0, 0, -0.1], [0.0, 0.0, 0.3], n * 1e-3).tolist() == [0.0, 0.0, 0.3]
    assert hand.energy > 0 and hand.damped == 0
    hand.force(0.06, [0, 0, -0.005], [0, 0, 0.1], [0.0, 0.0, 0.3], 0.0)  # the run started again
    assert hand.energy == 0.0
    # a force pushing the hand on along its motion, with no account to pay for it, is damped at once
    got = hand.force(0.061, [0, 0, -0.0049], [0, 0, 0.1], [0.0, 0.0, 0.3], 0.001)
    assert got[2] < 0.3
