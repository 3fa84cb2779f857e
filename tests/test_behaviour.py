"""The behavioural check (`norton-cosim check --behaviour`, orchestrator/behaviour.py): a device written from
docs/ports.md alone (examples/units/press_device.py) passes it; each rule it breaks on purpose (its
``fault`` parameter) is caught by exactly that rule; the shipped device passes."""

from pathlib import Path

import pytest

from orchestrator.behaviour import FAIL, PASS, SKIP, check_behaviour

EXAMPLE = Path(__file__).resolve().parents[1] / "examples" / "units" / "press_device.py"
RULES = ("finite outputs", "force sign", "tool.position moves", "save and restore")


@pytest.fixture(scope="module")
def press_device(tmp_path_factory):
    from pythonfmu3.builder import FmuBuilder

    folder = tmp_path_factory.mktemp("press")
    return Path(FmuBuilder.build_FMU(EXAMPLE, dest=folder, canGetAndSetFMUState=True))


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
                                         ("nan", "finite outputs"), ("state", "save and restore")])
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
    assert [f.status for f in findings] == [SKIP] and "covers a consumer of the tool port" in findings[0].detail
