"""A unit written in C against the FMI 3 headers (examples/units/c_body/: the port's provider, the model of
examples/units/spring_body.py), compiled here: it conforms to the tool port, passes the behavioural check,
joins a system with the shipped device, gives the Python example's numbers, and saves and restores its
state. Skipped, with the reason, where there is no C compiler (.ci/run installs one)."""

import shutil
import sys
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]
pytestmark = pytest.mark.skipif(shutil.which("cc") is None and shutil.which("gcc") is None,
                                reason="no C compiler (cc or gcc) here; .ci/run installs gcc")


@pytest.fixture(scope="module")
def c_body(tmp_path_factory):
    sys.path.insert(0, str(ROOT / "examples" / "units" / "c_body"))
    try:
        from build import build
    finally:
        sys.path.pop(0)
    return build(tmp_path_factory.mktemp("c_body"))


def test_the_c_body_conforms_and_passes_the_behavioural_check(c_body, paper):
    from orchestrator.behaviour import PASS, check_behaviour
    from orchestrator.conformance import check_port
    from orchestrator.fmi import read_variables

    assert check_port(read_variables(c_body), "tool", "provider") == []
    from tests.test_behaviour import PROVIDER_RULES

    statuses = {f.rule: f.status for f in check_behaviour(c_body, "tool", "provider", paper["CoarseMesh"].parent)}
    assert all(statuses[rule] == PASS for rule in PROVIDER_RULES), statuses


def test_the_c_body_joins_a_system_and_gives_the_python_examples_numbers(c_body, spring_body, paper, tmp_path):
    """The shipped device presses each body 5 mm (the behavioural check's system, run for 1 s): the same
    force to rounding, so the C unit is the model written from the same page."""
    from orchestrator.behaviour import _provider_system, _start_above
    from orchestrator.recorders import read_signals
    from orchestrator.run import run_system

    forces = {}
    for name, fmu in (("c", c_body), ("python", spring_body)):
        path = tmp_path / f"{name}.toml"
        path.write_text(_provider_system(fmu, paper["CoarseMesh"].parent, 1.0, {}, _start_above(fmu, {})))
        header, data = read_signals(run_system(path, out=tmp_path / name, progress=False) / "signals.csv")
        forces[name] = data[:, header.index("device.rendered_force[3]")]
    assert np.abs(forces["c"]).max() > 0.01  # N: pressed
    assert np.abs(forces["c"] - forces["python"]).max() <= 1e-12


def test_the_c_body_saves_and_restores_its_state(c_body):
    from orchestrator.fmi import FmuSlave

    slave = FmuSlave(c_body, "body")
    try:
        slave.configure(0.0)
        slave.setup(0.0)

        def steps(n, t):
            slave.set({"tool.f": [0.0, 0.0, -0.05]})
            for k in range(n):
                slave.do_step(t + k * 1e-3, 1e-3)
            return np.asarray(slave.get(["tool.u"])["tool.u"], dtype=float).ravel()

        steps(5, 0.0)
        state = slave.save()
        first = steps(5, 0.005)
        slave.restore(state)
        again = steps(5, 0.005)
        assert np.array_equal(first, again) and first[2] < 0  # the same steps again, pushed down
    finally:
        slave.terminate()
