"""Pipelining a Norton port (docs/design.md, "Pipelining a Norton port"): the consumer forms each
interval's equivalent itself from what the provider published during the interval before, so neither
waits for the other at a coarse point. The scheme must be the sequential one, to rounding.

    parent (Hex20, 36 outside bricks) --region port, 135 DOFs-- child (32 Hex32 bricks) <- load
"""

import numpy as np
import pytest

from reference.harness import Load, TwoLevel, half_sine_pulse, smooth_indentation
from models.errors import ModelError
from models.norton import Pipeline
from reference.schemes import EndPipeline, provider_for
from tests.layered import CENTRE_TOP, coupled_body

H_FINE = 1e-3  # s
FINE_STEPS = 400


def _load(body, kind, m):
    node = body.surface_node_nearest(CENTRE_TOP)
    if kind == "force":
        return Load(node, 2, force=half_sine_pulse(0.05, 5 * m * H_FINE))
    return Load(node, 2, displacement=smooth_indentation(2e-3, frequency=2.0))


@pytest.mark.parametrize("damped", [True, False])
@pytest.mark.parametrize("m", [1, 2, 10])
@pytest.mark.parametrize("kind", ["force", "displacement"])
@pytest.mark.parametrize("scheme", ["mean", "end"])
def test_the_pipelined_coupling_is_the_sequential_one(damped, m, kind, scheme):
    body = coupled_body(damped=damped)
    load = _load(body, kind, m)
    sequential = TwoLevel(body, H_FINE, m, load, scheme=scheme)
    pipelined = TwoLevel(body, H_FINE, m, load, pipelined=True, scheme=scheme)
    a, b = sequential.run(FINE_STEPS // m), pipelined.run(FINE_STEPS // m)
    for key, scale in (("load_f", "load_f"), ("load_u", "load_u"), ("energy", "energy"), ("drift", "load_u")):
        # (the drift, the gap between the two sides' port displacements, is itself at rounding for m = 1:
        # measured on the displacements' scale)
        assert np.abs(a[key] - b[key]).max() <= 1e-12 * np.abs(a[scale]).max(), key
    assert np.abs(a["load_f"]).max() > 1e-3  # N: the load reached the body
    # what the consumer formed is what the provider's own free steps gave
    f_scale = np.abs(pipelined.consumer.port_force()).max()
    assert pipelined.pipeline_mismatch <= 1e-12 * max(f_scale, 1e-3)


def test_with_drift_correction_off_too():
    body = coupled_body(damped=True)
    load = _load(body, "displacement", 5)
    a = TwoLevel(body, H_FINE, 5, load, drift_gain=0.0, scheme="end").run(80)
    b = TwoLevel(body, H_FINE, 5, load, drift_gain=0.0, pipelined=True, scheme="end").run(80)
    assert np.abs(a["load_f"] - b["load_f"]).max() <= 1e-12 * np.abs(a["load_f"]).max()


def test_the_next_f_eq0_is_this_f_eq1_and_the_rest_is_affine_in_the_port_force():
    # the "end" scheme
    rng = np.random.default_rng(7)
    n = 4
    B1, D = rng.normal(size=(n, n)), rng.normal(size=(n, n))
    pipe = EndPipeline(B1, D)
    f_eq0, f_eq1, spec, u_free, held = (rng.normal(size=n) for _ in range(5))
    f0, f1, u = pipe.next_interval((f_eq0, f_eq1), spec, u_free, held, held)  # no change of force: the speculation
    assert np.array_equal(f0, f_eq1) and np.array_equal(f1, spec) and np.array_equal(u, u_free)
    delta = rng.normal(size=n)
    f0, f1, u = pipe.next_interval((f_eq0, f_eq1), spec, u_free, held, held + delta)
    assert np.array_equal(f0, f_eq1)
    assert np.allclose(f1, spec + B1 @ delta, rtol=0, atol=1e-14) and np.allclose(u, u_free + D @ delta, atol=1e-14)


def test_the_mean_schemes_next_line_passes_through_the_formed_mean_with_the_change_as_its_slope():
    rng = np.random.default_rng(8)
    n = 4
    B1, D = rng.normal(size=(n, n)), rng.normal(size=(n, n))
    pipe = Pipeline(B1, D)
    f_eq0, f_eq1, spec, u_free, held = (rng.normal(size=n) for _ in range(5))
    delta = rng.normal(size=n)
    f0, f1, u = pipe.next_interval((f_eq0, f_eq1), spec, u_free, held, held + delta)
    F, F_this = spec + B1 @ delta, 0.5 * (f_eq0 + f_eq1)
    assert np.allclose(0.5 * (f0 + f1), F, rtol=0, atol=1e-14)
    assert np.allclose(f1 - f0, F - F_this, rtol=0, atol=1e-14)
    assert np.allclose(u, u_free + D @ delta, rtol=0, atol=1e-14)
    with pytest.raises(ModelError, match="unknown coupling scheme 'middle'"):
        provider_for("dynamic", "middle")


def test_pipelining_needs_the_dynamic_coupling():
    body = coupled_body()
    with pytest.raises(ModelError, match="pipelining needs the dynamic coupling"):
        TwoLevel(body, H_FINE, 5, _load(body, "force", 5), mode="static-schur", pipelined=True)


def test_pipelining_keeps_the_providers_state():
    # forming B1 and D and the speculative step leave the provider where it was
    body = coupled_body()
    driver = TwoLevel(body, H_FINE, 4, _load(body, "force", 4))
    driver.run(3)
    s = driver.provider.stepper
    before = (s.u.copy(), s.v.copy(), s.a.copy(), s.steps)
    driver.provider.pipeline_matrices()
    driver.provider.speculate()
    assert all(np.array_equal(x, y) for x, y in zip(before[:3], (s.u, s.v, s.a))) and s.steps == before[3]
