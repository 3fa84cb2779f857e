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


def test_another_port_or_role_is_said_not_checked(press_device, paper):
    findings = check_behaviour(press_device, "region", "consumer", paper["CoarseMesh"].parent)
    assert [f.status for f in findings] == [SKIP] and "covers the tool port" in findings[0].detail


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


def test_the_device_watch_says_each_broken_rule_once_and_nothing_of_a_good_device():
    from models.units.contact import DeviceWatch

    up, h = [0.0, 0.0, 1.0], 1e-3
    watch = DeviceWatch(frozen_after=0.01)
    said = [m for k in range(30) for m in watch.see(k * h, h, [0.0, 0.0, 0.02], [0.01, 0.01, 0.02], up)]
    assert len(said) == 2 and "points out of the body" in said[0] and "where it started" in said[1]
    good = DeviceWatch(frozen_after=0.01)  # pushes in, its tip moving down, then holding still
    assert not [m for k in range(30) for m in good.see(k * h, h, [0.0, 0.0, -0.02], [0.01, 0.01, 0.02 - min(k, 5) * 1e-4], up)]
