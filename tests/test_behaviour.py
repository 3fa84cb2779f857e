"""The behavioural check (`norton-cosim check --behaviour`, orchestrator/behaviour.py): a device written from
docs/ports.md alone (examples/units/press_device.py) passes it; each rule it breaks on purpose (its
``fault`` parameter) is caught by exactly that rule; the shipped device passes. And, on the wall clock, its
records carry its own time."""


import numpy as np
import pytest

from orchestrator.behaviour import FAIL, PASS, SKIP, check_behaviour
from tests.conftest import PRESS_DEVICE as EXAMPLE
from tests.conftest import SPRING_BODY as SPRING
RULES = ("finite outputs", "force sign", "tool.position moves", "save and restore", "response to f_eq", "response to Z")


def _statuses(findings) -> dict:
    return {f.rule: f.status for f in findings}


def test_the_example_device_needs_nothing_of_the_project():
    text = EXAMPLE.read_text()
    assert not [line for line in text.splitlines() if line.startswith(("import ", "from ")) and
                any(p in line for p in ("models", "orchestrator", "fmus", "ports"))]


def test_the_example_device_passes_every_rule_against_the_papers_body(press_device, paper):
    statuses = _statuses(check_behaviour(press_device, "tool", "consumer", paper["CoarseMesh"].parent))
    assert all(statuses[rule] == PASS for rule in RULES), statuses
    assert statuses["energy at the port"] == SKIP  # said, not passed


@pytest.mark.parametrize("fault, rule", [("sign", "force sign"), ("frozen", "tool.position moves"),
                                         ("nan", "finite outputs"), ("state", "save and restore"),
                                         ("f_eq", "response to f_eq"), ("Z", "response to Z")])
def test_each_broken_rule_is_caught_by_that_rule(press_device, paper, fault, rule):
    findings = check_behaviour(press_device, "tool", "consumer", paper["CoarseMesh"].parent,
                               parameters={"fault": fault})
    failed = {f.rule for f in findings if f.status == FAIL}
    assert failed == {rule}, [f.line() for f in findings]


def test_the_shipped_device_passes(paper):
    statuses = _statuses(check_behaviour(paper["HapticDevice"], "tool", "consumer", paper["CoarseMesh"].parent))
    assert all(statuses[rule] == PASS for rule in RULES), statuses


def test_the_command_says_each_rule_in_a_line_and_fails_on_a_broken_one(press_device, paper, capsys):
    from orchestrator.cli import main

    args = ["check", str(press_device), "--port", "tool:consumer", "--behaviour", "--ports-only",
            "--partners", str(paper["CoarseMesh"].parent)]
    assert main(args) == 0
    out = capsys.readouterr().out
    assert "0 rules broken" in out and all(rule in out for rule in RULES)
    assert main(args + ["--parameter", "fault=sign"]) == 1
    out = capsys.readouterr().out
    assert "1 rule broken" in out and "FAIL  force sign: tool.f pushes the body out" in out
    assert main(["check", str(press_device), "--behaviour"]) == 2  # which port?
    assert "--behaviour needs the one port" in capsys.readouterr().err


def test_another_port_is_said_not_checked_and_a_device_has_no_region_port(press_device, paper):
    findings = check_behaviour(press_device, "handover", "consumer", paper["CoarseMesh"].parent)
    assert [f.status for f in findings] == [SKIP] and "covers the tool port and the region port" in findings[0].detail
    findings = check_behaviour(press_device, "region", "consumer", paper["CoarseMesh"].parent)
    assert [f.status for f in findings] == [FAIL] and "no region port as consumer" in findings[0].detail


@pytest.mark.parametrize("unit, port, role", [("FineMesh", "region", "consumer"), ("CoarseMesh", "region", "provider"),
                                              ("FineMesh", "tool", "provider"), ("CoarseMesh", "tool", "provider")])
def test_the_shipped_meshes_pass_in_their_seats_of_the_palpation_system(paper, unit, port, role):
    findings = check_behaviour(paper[unit], port, role, paper["CoarseMesh"].parent, seconds=0.35)
    statuses = _statuses(findings)
    assert set(statuses.values()) == {PASS}, [f.line() for f in findings]
    expected = {"region": {"finite outputs", "energy at the port", "save and restore"} | (
        {"Z symmetric positive definite", "the version rule"} if role == "provider" else set()),
        "tool": {"finite outputs", "Z symmetric positive definite", "the version rule", "a press is resisted",
                 "energy at the port", "save and restore"}}[port]
    assert set(statuses) == expected
    if port == "tool":  # it rendered the press itself: the coarse mesh where no region is, the child over its own
        assert "feels up to" in next(f.detail for f in findings if f.rule == "a press is resisted")


def test_a_device_on_the_wall_clock_is_recorded_at_its_own_time(press_device, paper, tmp_path):
    # its tip is a known function of its time: recorded beside the time its loop had reached (not the master's
    # tick, which it may lead), every row's position is that function of the recorded time, exactly
    from orchestrator.behaviour import _system
    from orchestrator.recorders import read_signals
    from orchestrator.run import run_system

    system = tmp_path / "press.toml"
    system.write_text(_system(press_device, paper["CoarseMesh"].parent, 0.3, {}))
    for execution, out in (("haptic-loop", tmp_path / "loop"), (None, tmp_path / "deterministic")):
        run_system(system, out=out, progress=False, execution=execution)
    header, data = read_signals(tmp_path / "loop" / "signals.csv")
    own, z = data[:, header.index("unit.time")], data[:, header.index("unit.tool.position[3]")]
    assert np.all(own >= data[:, 0] - 1e-12) and np.all(np.diff(own) >= 0)  # the master waits for the loop
    assert np.abs(z - (0.043 - np.minimum(0.02 * own, 0.006))).max() <= 1e-12
    header, _ = read_signals(tmp_path / "deterministic" / "signals.csv")
    assert "unit.time" not in header  # stepped by the master: its values are the tick's


PROVIDER_RULES = ("finite outputs", "Z symmetric positive definite", "the version rule", "a press is resisted",
                  "energy at the port", "save and restore")


def test_a_body_written_from_the_contract_passes_as_the_tool_ports_provider(spring_body, paper):
    assert not [line for line in SPRING.read_text().splitlines() if line.startswith(("import ", "from ")) and
                any(p in line for p in ("models", "orchestrator", "fmus", "ports"))]
    statuses = _statuses(check_behaviour(spring_body, "tool", "provider", paper["CoarseMesh"].parent))
    assert all(statuses[rule] == PASS for rule in PROVIDER_RULES), statuses


@pytest.mark.parametrize("fault, rule", [("asymmetric", "Z symmetric positive definite"),
                                         ("version", "the version rule"), ("nan", "finite outputs"),
                                         ("energy", "energy at the port"), ("state", "save and restore")])
def test_each_rule_a_body_breaks_is_caught_by_that_rule(spring_body, paper, fault, rule):
    findings = check_behaviour(spring_body, "tool", "provider", paper["CoarseMesh"].parent,
                               parameters={"fault": fault})
    assert {f.rule for f in findings if f.status == FAIL} == {rule}, [f.line() for f in findings]


def test_a_run_warns_of_a_device_whose_force_pulls_or_whose_tip_never_moves(press_device, paper, tmp_path, capsys):
    """Not only `check --behaviour`: a run itself says, once, when the body's unit sees the device's force
    pull it (a sign error) or the device push with its tip where it started (a tip never published)."""
    from orchestrator.behaviour import _system
    from orchestrator.run import run_system
    from orchestrator.seats import OVER_NO_REGION

    said = {"sign": "points out of the body, along its outward normal", "frozen": "with tool.position where it started"}
    for fault in ("sign", "frozen", "none"):
        path = tmp_path / f"{fault}.toml"
        path.write_text(_system(press_device, paper["CoarseMesh"].parent, 0.6, {"fault": fault}))
        run_system(path, out=tmp_path / fault, progress=False)
        err = capsys.readouterr().err
        for kind, text in said.items():
            assert (text in err) == (kind == fault), (fault, err)
        if fault != "none":
            assert err.count(said[fault]) == 1  # once
    # where no child region is, the coarse mesh renders the contact, and watches the device the same way
    path = tmp_path / "coarse.toml"
    path.write_text(_system(press_device, paper["CoarseMesh"].parent, 0.6, {"fault": "sign", "start": OVER_NO_REGION}))
    run_system(path, out=tmp_path / "coarse", progress=False)
    err = capsys.readouterr().err
    assert err.count(said["sign"]) == 1 and "where no child region is" in err, err


def test_the_device_watch_says_each_broken_rule_once_and_nothing_of_a_good_device():
    from models.units.contact import DeviceWatch

    up, h = [0.0, 0.0, 1.0], 1e-3
    watch = DeviceWatch(frozen_after=0.01)
    said = [m for k in range(30) for m in watch.see(k * h, h, [0.0, 0.0, 0.02], [0.01, 0.01, 0.02], up)]
    assert len(said) == 2 and "points out of the body" in said[0] and "where it started" in said[1]
    good = DeviceWatch(frozen_after=0.01)  # pushes in, its tip moving down, then holding still
    assert not [m for k in range(30) for m in good.see(k * h, h, [0.0, 0.0, -0.02], [0.01, 0.01, 0.02 - min(k, 5) * 1e-4], up)]


# --- the region port's rules (orchestrator.seats.RegionWatch), on stand-ins that each break one ------------

class _Var:
    def __init__(self, causality, vtype="Real"):
        self.causality, self.type = causality, vtype


class _SpringBed:
    """A region provider of 3 port DOFs: a spring k to ground with a damper c, stepped by the trapezoidal
    rule with the mean port force (passive, exactly: the work of f on the port's displacement is the
    spring's energy plus the damper's loss); ``fault`` breaks one rule."""

    def __init__(self, fault=None, k=20.0, c=0.5, H=0.01):
        self.fault, self.k, self.c, self.H = fault, k, c, H
        self.u, self.f, self.version, self.steps = np.zeros(3), np.zeros(3), 1, 0

    def Z(self):
        z = (self.c + 0.5 * self.k * self.H) * np.eye(3)
        if self.fault == "asymmetric":
            z[0, 1] += 0.1
        if self.fault == "silent":  # stiffer after ten steps, the version kept
            z *= 1.0 + (self.steps >= 10)
        if self.fault == "nan" and self.steps == 7:
            z[1, 1] = np.nan
        return z

    def do_step(self, t, h):
        f = -self.f if self.fault == "active" else self.f  # (active: it moves along the force it resists)
        a, b = 1.0 / h + self.k / (2 * self.c), 1.0 / h - self.k / (2 * self.c)
        self.u = (b * self.u + f / self.c) / a
        self.steps += 1

    def get(self, names):
        values = {"region.Z": self.Z().ravel(), "region.version": [self.version], "region.u": self.u.copy(),
                  "region.f": self.f.copy()}
        return {n: values[n] for n in names}

    def save(self):
        return (self.u.copy(), self.steps)

    def restore(self, state):
        if self.fault != "state":  # (state: it keeps where it was instead)
            self.u, self.steps = state[0].copy(), state[1]


class _Master:
    active = frozenset({"provider", "consumer"})

    def time_of(self, T):
        return T * 1e-3


def _watched(fault=None, checked="provider", seconds=0.2):
    from orchestrator.seats import RegionWatch

    class System:
        ticks, base_tick = {"provider": 10, "consumer": 1}, 1e-3
        variables = {"provider": {n: _Var(c) for n, c in (("region.Z", "output"), ("region.version", "output"),
                                                          ("region.u", "output"), ("region.f", "input"))},
                     "consumer": {}}
    bed = _SpringBed(fault)
    watch = RegionWatch(System, {"provider": bed, "consumer": object()}, "provider", "consumer", checked, seconds)
    master = _Master()
    for T in range(1, int(round(seconds / 1e-3)) + 1):
        bed.f = np.array([0.0, 0.0, -0.05 * min(1.0, T * 1e-3 / 0.1)])  # a press over 0.1 s, then held
        if not T % 10:
            bed.do_step(T * 1e-3 - 0.01, 0.01)
        watch.on_tick(master, T)
    return _statuses(watch.findings())


@pytest.mark.parametrize("fault, rule", [("asymmetric", "Z symmetric positive definite"), ("silent", "the version rule"),
                                         ("nan", "finite outputs"), ("active", "energy at the port"),
                                         ("state", "save and restore")])
def test_each_rule_a_region_provider_breaks_is_caught_by_that_rule(fault, rule):
    assert set(_watched().values()) == {PASS}  # the stand-in as it should be passes every rule
    statuses = _watched(fault)
    assert statuses[rule] == FAIL and [r for r, s in statuses.items() if s == FAIL] == [rule], statuses


def test_a_region_consumer_that_pushes_its_provider_with_nothing_pushing_it_makes_energy():
    # nothing comes into the consumer through a tool port, yet its port force does work on the provider
    assert _watched(checked="consumer")["energy at the port"] == FAIL
