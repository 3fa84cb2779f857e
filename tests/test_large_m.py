"""The coupling at large rate ratios (issue 21; docs/design.md, "The mean-force scheme", "The port's
spring" and "The rest's trend"), measured as in tests/large_m.py: undamped energy after a pulse, damped force error against the
monolithic body at H.

    parent (Hex20, 891 or 5,343 DOFs) --region port, 135 DOFs, step H = m h-- child (32 Hex32, h = 1 ms)
"""

import numpy as np
import pytest

from tests.large_m import MATERIALS, MS, PULSE_INTERVALS, body, energy_run, force_errors


@pytest.mark.parametrize("E", MATERIALS)
@pytest.mark.parametrize("m", MS)
def test_undamped_energy_never_rises_above_its_end_of_pulse_value(E, m):
    run = energy_run("paper", E, m)
    assert (run.relative.size + PULSE_INTERVALS) * m >= 10_000  # fine steps
    assert np.all(np.isfinite(run.relative))
    assert run.largest <= 1.02
    assert run.last < 1.0 or m == 1  # m = 1 is the monolithic body: it keeps its energy


@pytest.mark.parametrize("E", MATERIALS)
@pytest.mark.parametrize("m", [m for m in MS if m > 1])
def test_damped_force_error_no_larger_than_the_monolithic_body_at_H(E, m):
    error, bar, _ = force_errors("paper", E, m)
    assert bar > 0
    assert error <= bar


@pytest.mark.parametrize("E", MATERIALS)
@pytest.mark.parametrize("m", [20, 50, 100])
def test_on_a_parent_of_5k_dofs_the_energy_holds(E, m):
    assert body("medium", E, False).layers.parent.n_dofs >= 5_000
    run = energy_run("medium", E, m)
    assert np.all(np.isfinite(run.relative)) and run.largest <= 1.02


@pytest.mark.parametrize("E", MATERIALS)
@pytest.mark.parametrize("m", [20, 50, 100])
def test_on_a_parent_of_5k_dofs_the_force_error_is_no_larger_than_the_monolithic_body_at_H(E, m):
    error, bar, _ = force_errors("medium", E, m)
    assert 0 < error <= bar


def test_without_the_rests_trend_the_soft_larger_parent_at_m_50_is_above_the_bar():
    # the control: the rest of the equivalent force flat beside the spring (as the spring first had it)
    error, bar, _ = force_errors("medium", 5e3, 50, trend=False)
    assert error > 1.2 * bar  # measured 1.48 times the bar


@pytest.mark.parametrize("m", [20, 50, 100])
def test_without_the_spring_the_error_is_above_the_bar(m):
    # the control: the damper alone (the scheme before the port's spring) misses the bar at these m
    error, bar, _ = force_errors("paper", 30e3, m, spring=False)
    assert error > 1.2 * bar


@pytest.mark.parametrize("m", [50, 100])
def test_the_end_scheme_makes_energy_there(m):
    # the control: the earlier scheme, velocity-continuous with its drift correction, fails the bound
    assert energy_run("paper", 30e3, m, scheme="end").largest > 1.5
