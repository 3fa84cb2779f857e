"""Norton coupling of the paper's body against the monolithic reference.

    parent (Hex20, 36 outside bricks) --region port, 135 DOFs-- child (32 Hex32 bricks) <- load

Static exactness, m = 1 exactness, stability for m = 2..20 undamped, accuracy at m = 10 damped.
"""

import numpy as np
import pytest

from reference.harness import Load, Monolithic, TwoLevel, half_sine_pulse, smooth_indentation, static_solutions
from models.errors import ModelError
from tests.layered import CENTRE_TOP, coupled_body

H_FINE = 1e-3  # s


def load_node(body):
    return body.surface_node_nearest(CENTRE_TOP)


@pytest.mark.parametrize("kind", ["force", "displacement"])
def test_static_coupled_solution_equals_monolithic(kind):
    body = coupled_body()
    value = {"force": {"force": -0.05}, "displacement": {"displacement": -2e-3}}[kind]
    coupled, mono = static_solutions(body, load_node(body), 2, **value)
    assert np.abs(coupled - mono).max() < 1e-9 * np.abs(mono).max()
    assert np.abs(mono).max() > 1e-4  # the body did deform


def test_m1_trajectory_equals_monolithic_over_1000_steps():
    body = coupled_body()
    load = Load(load_node(body), 2, force=half_sine_pulse(0.05, 0.05))
    coupled = TwoLevel(body, H_FINE, 1, load)
    mono = Monolithic(body, H_FINE, load)
    worst_load, worst_port, scale = 0.0, 0.0, 0.0
    for _ in range(1000):
        coupled.interval()
        mono.step()
        u_load = coupled.consumer.stepper.u[coupled.dof]
        worst_load = max(worst_load, abs(u_load - mono.stepper.u[mono.dof]))
        scale = max(scale, abs(mono.stepper.u[mono.dof]))
        up, uc = coupled.port_displacements()
        worst_port = max(worst_port, np.abs(up - mono.port_displacement()).max(),
                         np.abs(uc - mono.port_displacement()).max())
    assert scale > 1e-4
    assert worst_load < 1e-9 * scale
    assert worst_port < 1e-9 * scale


@pytest.mark.parametrize("m", [2, 3, 5, 10, 20])
def test_undamped_energy_stays_bounded_after_a_pulse(m):
    body = coupled_body(damped=False)
    pulse_intervals = 5
    load = Load(load_node(body), 2, force=half_sine_pulse(0.05, pulse_intervals * m * H_FINE))
    run = TwoLevel(body, H_FINE, m, load).run(3000)  # a too-large drift gain grows after ~2000 at m = 3
    after_pulse = run["energy"][pulse_intervals - 1]
    assert after_pulse > 0
    assert run["energy"][pulse_intervals:].max() <= 1.02 * after_pulse
    assert np.all(np.isfinite(run["load_u"]))


def test_m10_force_error_no_larger_than_monolithic_at_the_coarse_step():
    body = coupled_body()
    m, n_fine = 10, 2000
    load = Load(load_node(body), 2, displacement=smooth_indentation(2e-3, frequency=1.0))
    reference = Monolithic(body, H_FINE, load).run(n_fine, every=m)["load_f"]
    coupled = TwoLevel(body, H_FINE, m, load).run(n_fine // m)["load_f"]
    coarse = Monolithic(body, m * H_FINE, load).run(n_fine // m)["load_f"]

    def rms_error(x):
        return np.sqrt(np.mean((x - reference) ** 2)) / np.sqrt(np.mean(reference**2))

    assert np.abs(reference).max() > 1e-2  # N: the indentation is felt
    assert rms_error(coupled) <= rms_error(coarse)
    assert rms_error(coupled) < 1e-3


def test_drift_correction_releases_the_locked_in_interface_gap():
    # the "end" scheme matches port velocities at coarse points, so the displacements creep apart
    body = coupled_body(damped=False)
    load = Load(load_node(body), 2, force=half_sine_pulse(0.05, 0.05))
    plain = TwoLevel(body, H_FINE, 10, load, drift_gain=0.0, scheme="end").run(1000)["drift"]
    corrected = TwoLevel(body, H_FINE, 10, load, scheme="end").run(1000)["drift"]
    # without correction the gap stays; with it, it dies out
    assert plain[-100:].max() > 0.5 * plain.max()
    assert corrected[-100:].max() < 1e-2 * plain[-100:].max()


@pytest.mark.parametrize("m", [2, 10, 50])
def test_the_mean_scheme_keeps_the_port_displacements_together_without_a_correction(m):
    body = coupled_body(damped=False)
    load = Load(load_node(body), 2, force=half_sine_pulse(0.05, 5 * m * H_FINE))
    run = TwoLevel(body, H_FINE, m, load).run(2000 // m)
    gap_end = TwoLevel(body, H_FINE, m, load, drift_gain=0.0, scheme="end").run(2000 // m)["drift"]
    response = np.abs(run["load_u"]).max()
    assert response > 1e-6
    assert run["drift"].max() < 1e-10 * response  # rounding: equal at every coarse point
    assert gap_end.max() > 1e-4 * response  # where the "end" scheme, uncorrected, has drifted


def test_static_schur_mode_runs_and_is_less_accurate_than_dynamic():
    body = coupled_body()
    m, n_fine = 10, 1000
    load = Load(load_node(body), 2, displacement=smooth_indentation(2e-3, frequency=1.0))
    reference = Monolithic(body, H_FINE, load).run(n_fine, every=m)["load_f"]
    errors = {mode: np.abs(TwoLevel(body, H_FINE, m, load, mode=mode).run(n_fine // m)["load_f"] - reference).max()
              for mode in ("dynamic", "static-schur")}
    assert errors["dynamic"] < errors["static-schur"] < 0.05 * np.abs(reference).max()


def test_paper_diagonal_mode_grows_without_bound_on_this_body():
    # Measured, not hidden: one stiffness per port DOF ignores the strong coupling between
    # neighbouring port nodes, and the port-force feedback then grows without bound.
    body = coupled_body()
    load = Load(load_node(body), 2, displacement=smooth_indentation(2e-3, frequency=1.0))
    force = TwoLevel(body, H_FINE, 10, load, mode="static-diagonal").run(200)["load_f"]
    assert np.abs(force[-10:]).max() > 1e6 * np.abs(force[:10]).max()


def test_a_diverged_port_force_is_reported_as_such():
    body = coupled_body()
    coupled = TwoLevel(body, H_FINE, 2, Load(load_node(body), 2, force=lambda t: 0.0))
    with pytest.raises(ModelError, match="port force is not finite after 0 provider steps"):
        coupled.provider.correct(np.full(coupled.provider.n, np.nan))
    with pytest.raises(ModelError, match="port force must have 135 components"):
        coupled.provider.correct(np.zeros(3))


@pytest.mark.parametrize("kwargs,message", [
    ({"m": 2.5}, "rate ratio m must be a positive integer"),
    ({"m": 0}, "rate ratio m must be a positive integer"),
    ({"mode": "thevenin"}, "unknown coupling mode"),
    ({"scheme": "middle"}, "unknown coupling scheme 'middle'"),
])
def test_bad_driver_arguments(kwargs, message):
    body = coupled_body()
    args = {"h": H_FINE, "m": 2, "load": Load(load_node(body), 2, force=lambda t: 0.0)} | kwargs
    with pytest.raises(ModelError, match=message):
        TwoLevel(body, **args)


def test_the_mean_scheme_needs_an_average_acceleration_provider():
    from models.newmark import Newmark
    from models.norton import MeanProvider

    system = coupled_body().provider
    dissipative = Newmark(system.M, system.C, system.K, 0.01, bc=system.bc, dissipation=0.1)
    with pytest.raises(ModelError, match="mean-force scheme needs the provider's average-acceleration step"):
        MeanProvider(dissipative, coupled_body().port_provider)


@pytest.mark.parametrize("spring", [True, False])
@pytest.mark.parametrize("m", [2, 7, 40])
def test_the_consumers_profile_averages_to_F_starts_where_the_last_ended_and_spends_only_the_reserve(m, spring):
    body = coupled_body(damped=False)
    load = Load(load_node(body), 2, force=half_sine_pulse(0.05, 5 * m * H_FINE))
    driver = TwoLevel(body, H_FINE, m, load, spring=spring)
    c = driver.consumer
    assert (c.spring is not None) == spring
    Z_inv = np.linalg.inv(c.damper)  # what dissipates: beside a spring, Z - H S / 2
    continuous, rest, rhos = 0, None, []
    for _ in range(3000 // m):
        f_end, jumps, energy = c.f_end.copy(), c.jumps, sum(c.energy())
        driver.interval()
        nodes, budget = c.nodes, c.reserve  # the reserve this interval's shape was chosen with
        assert budget <= 0.01 * energy * (1 + 1e-12)  # capped when the interval before closed
        F = 0.5 * (c.f_eq0 + c.f_eq1)
        if spring:  # the profile is the rest, F less the spring's force at the interval's start ...
            F, before = F - c.spring @ c.interval_state().u0, rest
            rest = c.interval_state().rest
            assert np.array_equal(rest, F)
            # ... on the line of its change since the interval before, scaled by rho in [0, 1] (the bubble
            # is zero at the interval's end): the profile ends at rest + rho (rest - before) / 2
            trend = np.zeros_like(F) if before is None else rest - before
            end = nodes[-1] - rest
            rho = 2 * (end @ trend) / (trend @ trend) if trend.any() else 0.0
            assert -1e-9 <= rho <= 1 + 1e-9
            assert np.abs(end - 0.5 * rho * trend).max() <= 1e-9 * max(np.abs(rest).max(), 1e-12)
            rhos.append(rho)
        step_means = 0.5 * (nodes[1:] + nodes[:-1])
        assert np.abs(step_means.mean(axis=0) - F).max() <= 1e-12 * max(np.abs(F).max(), 1e-12)
        assert budget >= -1e-12 * sum(driver.provider.stepper.energy()) - 1e-30
        if c.jumps == jumps:  # started where the last interval ended ...
            assert np.array_equal(nodes[0], f_end)
            continuous += 1
        # ... or from a jump: either way the worst case of the shape fits the reserve
        dev = step_means - F
        worst = 0.25 * H_FINE * np.sum((dev @ Z_inv) * dev)
        assert worst <= max(budget, 0.0) * (1 + 1e-9) + 1e-30
    assert c.jumps + continuous == 3000 // m
    assert continuous > 0  # the reserve did pay for shapes that start where the last interval ended
    assert not spring or np.median(rhos) > 0  # the trend is used (rho median 0.03-0.8, m = 40 to 2)


def test_the_3x3_inverse_by_cofactors_equals_numpys_and_names_a_singular_matrix():
    from models.linalg import inverse, inverse3

    rng = np.random.default_rng(7)
    for _ in range(20):
        A = rng.normal(size=(3, 3)) * 10.0 ** rng.uniform(-4, 4)
        assert np.allclose(np.array(inverse3(A.tolist())) @ A, np.eye(3), atol=1e-9)
        assert np.allclose(inverse(A), np.linalg.inv(A), rtol=1e-9, atol=0)
    singular = [[1.0, 2.0, 3.0], [2.0, 4.0, 6.0], [0.0, 1.0, 1.0]]
    assert inverse3(singular) is None and inverse3([[float("nan")] * 3] * 3) is None
    with pytest.raises(np.linalg.LinAlgError):
        inverse(np.array(singular))


def test_a_tool_ports_impedance_on_floats_is_numpys_entry_by_entry():
    from types import SimpleNamespace

    from models.linalg import inverse
    from models.norton import ProviderPort

    port = SimpleNamespace(stepper=SimpleNamespace(gamma=0.5, dt=1e-3))  # what _impedance reads
    rng = np.random.default_rng(11)
    for _ in range(20):
        B = rng.normal(size=(3, 3)) * 10.0 ** rng.uniform(-6, 0)
        gram = B @ B.T + 1e-3 * np.eye(3)  # as a gram L M~^-1 L^T: symmetric positive definite
        Z = inverse(0.5 * 1e-3 * gram)
        assert np.array_equal(ProviderPort._impedance(port, gram), 0.5 * (Z + Z.T))
    for size in (2, 4):  # other sizes by numpy, as before
        gram = np.eye(size) * 2.0
        assert np.array_equal(ProviderPort._impedance(port, gram), np.eye(size) * 1e3)
    with pytest.raises(np.linalg.LinAlgError):
        ProviderPort._impedance(port, np.zeros((3, 3)))  # singular: numpy's error, as before


def test_the_port_spring_is_the_static_stiffness_and_leaves_a_positive_damper():
    from models.norton import MeanConsumer, MeanProvider, port_damper
    from reference.schemes import DamperOnlyProvider, StaticProvider

    body = coupled_body()
    H = 20 * H_FINE
    provider = MeanProvider(body.provider.stepper(H), body.port_provider)
    static = StaticProvider(body.provider.stepper(H), body.port_provider, "static-schur")
    S = provider.spring
    assert np.abs(S - static.matrix).max() <= 1e-9 * np.abs(S).max()  # the Schur complement of K at the port
    damper = port_damper(provider.matrix, S, H)
    assert np.linalg.eigvalsh(damper).min() > 0  # 2 Z / H is the Schur complement of K + 2 C / H + 4 M / H^2
    with pytest.raises(ModelError, match="stiffer than the impedance allows"):
        port_damper(provider.matrix, 3.0 * S, H)
    assert DamperOnlyProvider(body.provider.stepper(H), body.port_provider).spring is None
    c = body.consumer
    with pytest.raises(ModelError, match="needs the provider's step H"):
        MeanConsumer(c.M, c.C, c.K, H_FINE, body.port_consumer, provider.matrix, spring=S)
