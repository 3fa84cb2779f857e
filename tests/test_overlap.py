"""``overlap = true``: the slowest unit steps while the faster units step its next interval.

With mock units: what the master moves when, the order of the calls, a step that must be waited for,
a unit that breaks its promise, observers' reads and the checks of a description. With the paper's
FMUs: the overlapped coarse mesh (in a worker process of its own) gives the sequential run's signals and
fields, region switches and cuts included, because the fine mesh forms each interval's region
equivalent itself from the pipelining data (docs/design.md, "Overlapping the coarse mesh's step").
"""

import json

import numpy as np
import pytest

from orchestrator.errors import ScenarioError, SimulationError
from orchestrator.master import Master
from orchestrator.recorders import read_signals
from orchestrator.run import run_system
from orchestrator.rules import resolve
from tests.mock_slave import MockSlave
from tests.test_concurrent import _system
from tests.test_master import description, problems_of


class Deferred(MockSlave):
    """A mock unit that can step in the background: ``start_step`` notes the step, ``finish_step`` takes
    it (as a worker's reply would come); any other call first waits for it, as a worker's pipe does."""

    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        self.pending = None

    def start_step(self, t, h):
        self.log.append(("start", self.name, round(t, 12)))
        self.pending = (t, h)

    def finish_step(self):
        if self.pending is not None:
            t, h = self.pending
            self.pending = None
            self.log.append(("finish", self.name, round(t, 12)))
            self.do_step(t, h)

    def get_values(self, vtype, refs):
        self.finish_step()
        return super().get_values(vtype, refs)

    def set_values(self, vtype, refs, values):
        self.finish_step()
        super().set_values(vtype, refs, values)


def slow_and_fast(tmp_path, wait_when=lambda t: False, switch_at=None, overlap=True):
    """slow (5 ticks, overlapped) sends the time it reached to fast (1 tick), which sends its own back;
    slow.overlap.wait reads 1 when ``wait_when(t)`` for the step starting at t; ``switch_at``: slow's
    ``active`` output turns 1 at that time (fast is active while it is 0)."""
    log = []

    def slow_step(slave, t, h):
        slave.values["y"] = round(t + h, 12)
        slave.values["seen"] = slave.values["from_fast"]
        if switch_at is not None and t + h >= switch_at:
            slave.values["active"] = 1

    def fast_step(slave, t, h):
        slave.values["y"] = round(t + h, 12)
        log.append(("fast saw", round(t, 12), slave.values["from_slow"]))

    slow = Deferred("slow", inputs=["from_fast"], outputs=["y", "seen", "overlap.wait", "active"], step=slow_step,
                    log=log, integer=["overlap.wait", "active"])
    fast = MockSlave("fast", inputs=["from_slow"], outputs=["y"], step=fast_step, log=log)
    get = slow.get_values

    def reading(vtype, refs):  # overlap.wait: whether the step about to start must be waited for
        values = get(vtype, refs)
        names = [slow.by_ref[r].name for r in refs]
        return [int(wait_when(slow.values["y"])) if n == "overlap.wait" else v for n, v in zip(names, values)]
    slow.get_values = reading
    units = {"slow": {"step": 0.005, "overlap": overlap}, "fast": {"step": 0.001}}
    if switch_at is not None:
        units["fast"]["active_when"] = "slow.active == 0"
    desc = description(tmp_path, units, [{"signal": ["slow.y", "fast.from_slow"]},
                                          {"signal": ["fast.y", "slow.from_fast"]}], stop_time=0.02)
    system = resolve(desc, {"slow": slow.variables, "fast": fast.variables})
    return Master(system, {"slow": slow, "fast": fast}), log, slow


def test_an_overlapped_unit_steps_while_the_faster_one_steps_and_its_outputs_come_one_step_later(tmp_path):
    master, log, slow = slow_and_fast(tmp_path)
    master.run()
    # each of slow's steps starts at its tick, after fast's step, with fast's newest output ...
    starts = [(e[2], e[4]["from_fast"]) for e in log if e[0] == "step" and e[1] == "slow"]
    assert starts == [(0.0, 0.005), (0.005, 0.01), (0.01, 0.015), (0.015, 0.02)]
    events = [e[:3] for e in log if e[0] in ("start", "finish") or (e[0] == "step" and e[1] == "fast")]
    # ... and ends at its next tick, after fast has stepped the interval in between
    i = events.index(("start", "slow", 0.0))
    assert events[i + 1: i + 7] == [("step", "fast", t) for t in (0.005, 0.006, 0.007, 0.008, 0.009)] + [
        ("finish", "slow", 0.0)]
    # what fast saw: slow's output of its step to 0.005 from 0.01 on (one slow step later), not at 0.005
    saw = {t: x for e, t, x in (e for e in log if e[0] == "fast saw")}
    assert saw[0.005] == saw[0.009] == 0.0 and saw[0.01] == saw[0.014] == 0.005 and saw[0.015] == 0.01
    assert slow.pending is None  # the run ended with its last step taken


def test_a_step_that_must_be_waited_for_is_taken_in_order(tmp_path):
    # overlap.wait = 1 for the step from 0.005: it is taken at once, and fast sees its output from 0.01 on;
    # the next one (from 0.01) overlaps again, so its output reaches fast only at 0.02, the run's end
    master, log, _ = slow_and_fast(tmp_path, wait_when=lambda t: t == 0.005)
    master.run()
    saw = {t: x for e, t, x in (e for e in log if e[0] == "fast saw")}
    assert ("start", "slow", 0.005) not in [e[:3] for e in log] and ("start", "slow", 0.01) in [e[:3] for e in log]
    assert saw[0.005] == 0.0 and saw[0.01] == 0.01 and saw[0.015] == 0.01 and saw[0.019] == 0.01
    assert master.overlapped_steps == 3


def test_without_overlap_the_same_units_run_in_order(tmp_path):
    master, log, _ = slow_and_fast(tmp_path, overlap=False)
    master.run()
    saw = {t: x for e, t, x in (e for e in log if e[0] == "fast saw")}
    assert not [e for e in log if e[0] == "start"]
    assert saw[0.005] == 0.005 and saw[0.01] == 0.01


def test_an_overlapped_step_that_changes_the_active_units_stops_the_run(tmp_path):
    master, _, _ = slow_and_fast(tmp_path, switch_at=0.01)
    with pytest.raises(SimulationError, match="changed the active units, though its overlap.wait read 0"):
        master.run()


def test_observers_read_an_overlapped_unit_as_it_is_right_after_its_step(tmp_path):
    master, _, slow = slow_and_fast(tmp_path)
    rows = []

    class Reader:
        def on_tick(self, m, tick):
            m.when_settled("slow", lambda s, tick=tick: rows.append((tick, s.get_values("Real", [seen])[0])))

    seen = next(v.value_reference for v in slow.variables if v.name == "seen")
    master.observers.append(Reader())
    master._observers = [(1, o) for o in master.observers]
    master.run()
    assert [t for t, _ in rows] == list(range(0, 21))  # every tick (0: initialization), in order
    # slow.seen after its step that ends at tick T (5, 10, ...): fast's output at T, and until slow's next
    # step: what the sequential master reads at those ticks, though the step was still running then
    assert dict(rows)[5] == dict(rows)[9] == 0.005 and dict(rows)[10] == 0.01 and dict(rows)[20] == 0.02


def test_rows_waiting_for_a_step_that_failed_are_kept_with_that_units_cells_empty(tmp_path):
    from orchestrator.recorders import SignalRecorder

    master, _, slow = slow_and_fast(tmp_path)
    finish = slow.finish_step

    def failing():
        if slow.pending is not None and slow.pending[0] >= 0.01:
            slow.pending = None
            raise SimulationError("unit slow: step at t = 0.01 s failed")
        finish()
    slow.finish_step = failing
    system = master.system
    system.description.record_signals.extend([("slow", "y"), ("fast", "y")])
    recorder = SignalRecorder(system, tmp_path / "signals.csv", 1)
    master.observers.append(recorder)
    master._observers = [(1, recorder)]
    with pytest.raises(SimulationError, match="step at t = 0.01 s failed"):
        master.run()
    recorder.close()
    header, data = read_signals(tmp_path / "signals.csv")
    assert header == ["time", "slow.y", "fast.y"]
    # every tick up to the failure is there: slow's cells where its step had ended, empty after
    assert data.shape[0] == 20 and np.allclose(data[:, 0], np.arange(20) / 1000)
    assert np.all(np.isfinite(data[:15, 1])) and np.all(np.isnan(data[15:, 1]))
    assert np.allclose(data[:, 2], np.arange(20) / 1000)


def overlap_units():
    slow = MockSlave("slow", inputs=["x"], outputs=["y", "overlap.wait"], integer=["overlap.wait"])
    fast = MockSlave("fast", inputs=["y"], outputs=["x"])
    return {"slow": slow.variables, "fast": fast.variables}


@pytest.mark.parametrize("units, extra, message", [
    ({"slow": {"step": 0.005, "overlap": "yes"}}, {}, "overlap must be true or false"),
    ({"fast": {"step": 0.001, "overlap": True}}, {}, "overlap = true needs the slowest unit"),
    ({"slow": {"step": 0.005, "overlap": True}}, {"algorithm": "jacobi"}, 'needs algorithm = "fast-first"'),
    ({"slow": {"step": 0.005, "overlap": True}, "fast": {"step": 0.001, "overlap": True}}, {},
     "overlap = true on more than one unit"),
])
def test_descriptions_that_cannot_overlap_are_refused(tmp_path, units, extra, message):
    given = {"slow": {"step": 0.005}, "fast": {"step": 0.001}}
    for name, spec in units.items():
        given[name] = spec
    connections = [{"signal": ["slow.y", "fast.y"]}, {"signal": ["fast.x", "slow.x"]}]
    if message.startswith("overlap must"):
        with pytest.raises(ScenarioError, match=message):
            description(tmp_path, given, connections)
        return
    assert any(message in p for p in problems_of(tmp_path, given, connections, overlap_units(), **extra))


def test_an_overlapped_unit_must_say_when_to_wait(tmp_path):
    variables = overlap_units()
    variables["slow"] = [v for v in variables["slow"] if v.name != "overlap.wait"]
    problems = problems_of(tmp_path, {"slow": {"step": 0.005, "overlap": True}, "fast": {"step": 0.001}},
                           [{"signal": ["slow.y", "fast.y"]}, {"signal": ["fast.x", "slow.x"]}], variables)
    assert any("has no Integer output overlap.wait" in p for p in problems)


def test_a_slave_that_cannot_step_in_the_background_is_refused(tmp_path):
    slow = MockSlave("slow", inputs=["x"], outputs=["y", "overlap.wait"], integer=["overlap.wait"])
    fast = MockSlave("fast", inputs=["y"], outputs=["x"])
    desc = description(tmp_path, {"slow": {"step": 0.005, "overlap": True}, "fast": {"step": 0.001}},
                       [{"signal": ["slow.y", "fast.y"]}, {"signal": ["fast.x", "slow.x"]}])
    system = resolve(desc, {"slow": slow.variables, "fast": fast.variables})
    with pytest.raises(SimulationError, match="cannot step in the background"):
        Master(system, {"slow": slow, "fast": fast})


OVERLAPPED = {"step = 0.01\n": "step = 0.01\noverlap = true\n", "stop_time = 3.0": "stop_time = 2.5"}


@pytest.mark.parametrize("name", ["palpation", "cutting"])
def test_the_overlapped_coarse_mesh_gives_the_sequential_run(paper, tmp_path, name):
    reference = run_system(_system(paper, name, tmp_path / "ref", **{"stop_time = 3.0": "stop_time = 2.5"}),
                           out=tmp_path / "sequential", progress=False)
    path = _system(paper, name, tmp_path / "ov", **OVERLAPPED)
    overlapped = run_system(path, out=tmp_path / "overlapped", progress=False)
    (h1, a), (h2, b) = (read_signals(r / "signals.csv") for r in (reference, overlapped))
    assert h1 == h2 and a.shape == b.shape and a.shape[0] == 501
    assert set(a[:, h1.index("coarse.active_region")]) >= {0.0, 1.0}  # a region switch happened
    if name == "cutting":
        assert np.nanmax(a[:, h1.index("fine0.cut.count")]) > 0  # and cuts
    np.testing.assert_allclose(b, a, rtol=0, atol=1e-12)
    for j, column in enumerate(h1[1:], 1):  # and to rounding against each signal's size (a vector's largest entry)
        scale = np.nanmax(np.abs(a[:, [i for i, c in enumerate(h1) if c.split("[")[0] == column.split("[")[0]]]))
        assert np.nanmax(np.abs(b[:, j] - a[:, j])) <= 1e-11 * max(scale, 1e-30), column
    for field in ("coarse.field.u", "fine0.field.u", "fine1.field.u"):
        x, y = (np.load(r / "fields" / f"{field}.npz")["values"] for r in (reference, overlapped))
        np.testing.assert_allclose(y, x, rtol=0, atol=1e-12, equal_nan=True)
    timing = json.loads((overlapped / "timing.json").read_text())
    coarse = timing["units"]["coarse"]
    # every step ran alongside the children but the one that switches region (the run has one switch)
    assert coarse["steps"] == 250 and coarse["overlapped_steps"] == 249
    assert "overlap = true" in (overlapped / "run.toml").read_text()


def test_an_fmi2_build_cannot_overlap(paper2, tmp_path):
    path = _system(paper2, "palpation", tmp_path, **OVERLAPPED)
    with pytest.raises(ScenarioError, match="offers no pipelining data on its port region"):
        run_system(path, out=tmp_path / "run", progress=False)


def test_the_live_pages_reads_of_an_overlapped_unit_do_not_wait_for_its_step(tmp_path):
    """Master.latest (the live page's reads): while the overlapped unit's step runs, a read gives the value
    of that unit's last ended step and leaves the step running (a worker's reply is not waited for);
    the value is read again when the step has ended."""
    master, log, slow = slow_and_fast(tmp_path)
    seen = next(v.value_reference for v in slow.variables if v.name == "seen")
    rows = []

    class Page:  # a read every tick
        def on_tick(self, m, tick):
            value = m.latest("slow", "seen", lambda: slow.get_values("Real", [seen]))
            rows.append((tick, value[0], slow.pending is not None))

    master.observers.append(Page())
    master._observers = [(1, o) for o in master.observers]
    master.run()
    in_flight = {t for t, _, pending in rows if pending}
    assert in_flight == set(range(5, 21))  # every tick with a step running (the last ends after tick 20)
    assert [e[0] for e in log if e[0] in ("start", "finish")] == ["start", "finish"] * 4  # ended by the master
    value = dict((t, x) for t, x, _ in rows)
    # the value of the last step that had ended: one slow step behind what the recorders write for the
    # tick (0.005 from tick 5 on, 0.01 from 10: the test above), none ended before tick 10
    assert value[4] == value[9] == 0.0 and value[10] == value[14] == 0.005 and value[15] == value[19] == 0.01
    assert value[20] == 0.015
