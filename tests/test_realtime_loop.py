"""Real time with the device on the wall clock (orchestrator/paced.py): execution = "haptic-loop" (the
device in its worker, the rest in the master's process) and "concurrent" with real_time (every unit in a
worker). The loop is tested on palpation.toml for what does not depend on the machine's load: it steps
every device step of the run, records its lateness and its data's age, renders the press as the
deterministic run does, and leaves no process behind.

A late provider: the device's inputs held back on purpose by 1 to 20 of the fine unit's intervals in
simulated time (DelayedInputs: deterministic, independent of the load). The device renders the last
tool-port equivalent it has (a damper and a constant force), takes a late contact point only partly
along the normal, and tells the body which equivalent it solved its force against (tool.f_eq), from which
the body takes its port force as a wave (models.units.contact.held_correction). The undamped body's
energy then stays as the prompt run's; without tool.f_eq it grows 10^4 to 10^5 times (the control below),
as it did before: 580 to 10,000 times (docs/design.md, "Real time: the device never waits").
"""

import json
import os

import numpy as np
import pytest

from orchestrator.errors import ScenarioError
from orchestrator.master import Master
from orchestrator.opening import open_system
from orchestrator.recorders import SignalRecorder, read_signals
from orchestrator.run import run_system
from tests.test_concurrent import _alive, _system

FINE_STEP = 0.001


class DelayedInputs:
    """A slave whose inputs take effect ``delay`` s (simulated) after the master moved them: a provider
    late by that much, as the device on the clock sees it. Everything else goes straight through."""

    def __init__(self, slave, delay: float):
        self.slave, self.delay, self.now, self.queue = slave, delay, 0.0, []

    def __getattr__(self, name):
        return getattr(self.slave, name)

    def setter(self, vtype, refs):
        set_ = self.slave.setter(vtype, refs)
        return lambda values: self.queue.append((self.now + self.delay, set_, list(values)))

    def set_values(self, vtype, refs, values):
        self.setter(vtype, refs)(values)

    def do_step(self, t, h):
        due = [q for q in self.queue if q[0] <= t + 1e-9]
        for q in due:  # in the order they were moved
            q[1](q[2])
        self.queue = [q for q in self.queue if q[0] > t + 1e-9]
        self.slave.do_step(t, h)
        self.now = t + h


def _delayed_run(path, folder, delay: float, told: bool = True):
    """The run with the device's inputs ``delay`` s late; ``told`` False: the body is not given tool.f_eq."""
    desc, system, slaves = open_system(path)
    if not told:
        system.links = [link for link in system.links if link.input.name != "tool.f_eq"]
    if delay:
        slaves["device"] = DelayedInputs(slaves["device"], delay)
    return recorded_run(desc, system, slaves, folder)


def recorded_run(desc, system, slaves, folder):
    """The master run on ``slaves`` (as the caller wrapped them) with the description's signals recorded into
    ``folder`` (made here): signals.csv read back, (header, data)."""
    folder.mkdir()
    recorder = SignalRecorder(system, folder / "signals.csv", system.tick_of(desc.output_interval))
    master = Master(system, slaves, [recorder])
    try:
        master.initialize()
        master.run()
    finally:
        recorder.close()
        master.terminate()
    return read_signals(folder / "signals.csv")


@pytest.fixture(scope="module")
def held_runs(paper, tmp_path_factory):
    """Palpation, undamped (no Rayleigh damping), pressed and held, with the device's inputs late by
    0, 1, 3, 5 and 20 fine intervals, and late by 3 with the body not told what the device used ("3-blind")."""
    folder = tmp_path_factory.mktemp("held")
    path = _system(paper, "palpation", folder, **{
        "stop_time = 3.0": "stop_time = 2.5", "alpha = 2.0": "alpha = 0.0", "beta = 1e-3": "beta = 0.0",
        '"operator.preset" = "press-and-slide"': '"operator.preset" = "press"',
        '"coarse.energy"]': '"coarse.energy", "fine0.energy", "fine1.energy"]'})
    runs = {d: _delayed_run(path, folder / f"d{d}", d * FINE_STEP) for d in (0, 1, 3, 5, 20)}
    runs["3-blind"] = _delayed_run(path, folder / "blind", 3 * FINE_STEP, told=False)
    return runs


def _energy(header, data):
    """The body's: the coarse mesh's and its active child's (an inactive unit's column is empty)."""
    return sum(np.nan_to_num(data[:, header.index(f"{u}.energy")]) for u in ("coarse", "fine0", "fine1"))


@pytest.mark.parametrize("delay", [1, 3, 5, 20])
def test_a_late_provider_leaves_the_device_on_a_passive_model(held_runs, delay):
    (h0, base), (h, late) = held_runs[0], held_runs[delay]
    t = late[:, 0]
    e, e0 = _energy(h, late), _energy(h0, base)
    f, f0 = (x[:, h.index("device.rendered_force[3]")] for x in (late, base))
    assert np.all(np.isfinite(e)) and np.max(np.abs(f)) > 0.01  # it pressed (over 10 mN)
    held = t >= 1.2  # the press is over (1 s): nothing more goes in but what the operator holds
    assert e[held].max() <= 1.05 * e0[held].max(), "the delayed run gained energy over the prompt one"
    first, last = held & (t < 1.85), t >= 1.85
    assert e[last].max() <= 1.02 * e[first].max(), "the energy grows while the tool holds"
    # and it renders the press: within 2% RMS of the prompt run (measured 0.0-0.6% for 1 to 20 intervals)
    assert np.sqrt(np.mean((f - f0) ** 2)) <= 0.02 * np.sqrt(np.mean(f0 ** 2))


def test_without_the_equivalent_it_used_a_late_device_pumps_energy_into_the_body(held_runs):
    """The control: the same 3 intervals late, the body not given tool.f_eq, takes the device's force as
    it comes, and the delay closes an active loop through the contact (the energy held rose to 2.8e5 times
    the prompt run's, measured 2026-12-20, against 1.0003 times told)."""
    (h0, base), (_, blind), (_, told) = held_runs[0], held_runs["3-blind"], held_runs[3]
    held = base[:, 0] >= 1.2
    e0, e_blind, e_told = (_energy(h0, x)[held].max() for x in (base, blind, told))
    assert e_told <= 1.05 * e0 and e_blind > 2 * e0


def test_the_device_steps_on_the_clock_and_renders_the_press(paper, tmp_path):
    path = _system(paper, "palpation", tmp_path, **{"stop_time = 3.0": "stop_time = 1.5"})
    live = run_system(path, out=tmp_path / "live", progress=False, execution="haptic-loop")
    batch = run_system(path, out=tmp_path / "batch", progress=False)
    timing = json.loads((live / "timing.json").read_text())
    loop = timing["real_time"]["on_the_clock"]["device"]
    assert timing["execution"] == "haptic-loop" and 'real_time = true' in (live / "run.toml").read_text()
    assert loop["steps"] == 6000 and loop["lateness"]["count"] == 6000  # every step of 1.5 s at 4 kHz
    assert 0 <= loop["lateness"]["p50"] <= loop["lateness"]["max"]
    assert loop["input_delay"]["count"] > 0 and loop["input_age"]["p50"] >= 0  # the tool data arrived
    trace = loop["trace"]  # the worst of every 10 ms (40 steps): 150 entries, whose worst is the run's
    assert trace["every"] == pytest.approx(0.01) and len(trace["lateness_max"]) == len(trace["age_max"]) == 150
    assert max(trace["lateness_max"]) == loop["lateness"]["max"] and max(trace["age_max"]) == loop["input_age"]["max"]
    (h1, a), (h2, b) = read_signals(batch / "signals.csv"), read_signals(live / "signals.csv")
    # the same columns, and on the clock the device's own time beside the master's (docs/design.md, "Real time:
    # the device never waits", its records at their own time), never behind it
    assert h2 == h1[:1] + ["device.time"] + h1[1:] and a.shape[0] == b.shape[0]
    own = b[:, 1]
    assert np.all(own >= b[:, 0] - 1e-12)
    f_batch, f_live = a[:, h1.index("device.rendered_force[3]")], b[:, h2.index("device.rendered_force[3]")]
    pressed = a[:, 0] >= 1.0  # the press is done: a quasi-static force of about 40 mN
    assert f_batch[pressed].min() > 0.02
    # it renders the press however late its data (a loaded machine): the held equivalent gives the last
    # force (within 0.2-0.7% RMS of the deterministic run on a quiet machine: results/benchmarks/latency.md)
    assert 0.5 * f_batch[pressed].min() < f_live[pressed].min() and f_live[pressed].max() < 2 * f_batch[pressed].max()
    assert not _alive(_descendants()), "a worker outlived the run"


def _descendants(pid: int | None = None) -> set:
    """The descendants of ``pid`` (default: this process) but multiprocessing's resource tracker (which
    lives as long as its parent does)."""
    from pathlib import Path

    from tests.test_concurrent import _children

    def tracker(p):
        try:
            return b"resource_tracker" in (Path("/proc") / str(p) / "cmdline").read_bytes()
        except OSError:
            return False
    return {p for p in _children(os.getpid() if pid is None else pid) if not tracker(p)}


def test_concurrent_real_time_puts_the_device_on_the_clock(paper, tmp_path):
    path = _system(paper, "palpation", tmp_path, **{"stop_time = 3.0": "stop_time = 0.2"})
    folder = run_system(path, out=tmp_path / "out", progress=False, execution="concurrent", real_time=True)
    loop = json.loads((folder / "timing.json").read_text())["real_time"]["on_the_clock"]["device"]
    assert loop["steps"] == 800
    _, data = read_signals(folder / "signals.csv")
    assert data.shape[0] == 41 and np.isfinite(data).all()


def test_the_unit_on_the_clock_must_be_one_unconditioned_unit(paper, tmp_path):
    # (every unit at the device's step: a port's consumer steps at least as often as its provider)
    two = _system(paper, "palpation", tmp_path / "two", **{"step = 0.01": "step = 0.00025", "step = 0.001": "step = 0.00025"})
    with pytest.raises(ScenarioError, match="steps one unit on the wall clock, the fastest; coarse and .*and device"):
        open_system(two, execution="haptic-loop")
    gated = _system(paper, "palpation", tmp_path / "gated", **{
        'parameters = { "operator.preset"': 'active_when = "coarse.active_region == 0"\nparameters = { "operator.preset"'})
    with pytest.raises(ScenarioError, match="unit device steps on the wall clock .* cannot have active_when"):
        open_system(gated, execution="haptic-loop")


def _writer(name: str, sizes: list, rounds: int):
    from multiprocessing import shared_memory

    from orchestrator.paced import Slots

    shm = shared_memory.SharedMemory(name=name)
    try:
        block = Slots(sizes, shm.buf)
        for k in range(1, rounds + 1):
            block.write(0, float(k), [float(k)] * sizes[0])
        block.control[1] = 1.0
    finally:
        del block
        shm.close()


def test_a_reader_never_sees_half_a_write():
    """The shared block's rows (orchestrator/paced.py): one process writes rows of 2,000 equal values as
    fast as it can while this one reads; every row read is whole (all values the stamp's)."""
    import multiprocessing
    from multiprocessing import shared_memory

    from orchestrator.paced import Slots

    sizes = [2000]
    shm = shared_memory.SharedMemory(create=True, size=Slots.nbytes(sizes))
    try:
        block = Slots(sizes, shm.buf)
        block.array[:] = 0.0
        writer = multiprocessing.get_context("spawn").Process(target=_writer, args=(shm.name, sizes, 50_000))
        writer.start()
        reads, changed, last = 0, 0, 0.0
        while not block.control[1] and writer.is_alive() or reads == 0:
            _, stamp, values = block.read(0)
            assert np.all(values == stamp), "a torn row"
            reads, changed, last = reads + 1, changed + (stamp != last), stamp
        writer.join(30)
        assert writer.exitcode == 0 and changed > 10  # it read many different rows while they were written
    finally:
        del block
        shm.close()
        shm.unlink()


@pytest.mark.parametrize("how", ["sigint", "sigkill"])
def test_no_process_outlives_a_haptic_loop_run(paper, tmp_path, how):
    """Ctrl-C stops the run with its figures on disk; a killed master takes the device's worker with it."""
    import subprocess
    import sys
    import time

    from tests.test_concurrent import ROOT, stop_and_reap

    path = _system(paper, "palpation", tmp_path, **{"stop_time = 3.0": "stop_time = 600.0"})
    out = tmp_path / "out"
    proc = subprocess.Popen([sys.executable, "-m", "orchestrator.cli", "run", str(path), "--haptic-loop", "--out", str(out)],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=ROOT,
                            env=dict(os.environ, PYTHONPATH=str(ROOT)), start_new_session=True)
    deadline, workers = time.monotonic() + 120, set()
    while time.monotonic() < deadline:  # stepping: the device's worker is up and rows are being written
        workers = _descendants(proc.pid)
        if workers and (out / "signals.csv").is_file() and len((out / "signals.csv").read_text().splitlines()) > 50:
            break
        time.sleep(0.2)
    assert workers, "the device's worker did not start"
    if stop_and_reap(proc, workers, how):
        loop = json.loads((out / "timing.json").read_text())["real_time"]["on_the_clock"]["device"]
        assert loop["steps"] > 0
