"""Average-acceleration Newmark: energy conservation, damped decay, prescribed motion, bad input."""

import numpy as np
import pytest
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from models.errors import LoadError, ModelError
from models.fe import Dirichlet, RayleighDamping, solve_static
from models.newmark import Newmark
from tests.beams import Cantilever


def sdof(m=2.0, k=800.0, c=0.0):
    return [sp.csr_matrix([[x]]) for x in (m, c, k)]


def relative_energy_drift(stepper, steps=10_000):
    """Largest |E(t) - E(0)| / E(0) over ``steps`` unloaded steps."""
    e0 = sum(stepper.energy())
    worst = 0.0
    for _ in range(steps):
        stepper.step()
        worst = max(worst, abs(sum(stepper.energy()) - e0))
    return worst / e0


def test_undamped_single_dof_conserves_energy_over_ten_thousand_steps():
    M, C, K = sdof()
    period = 2 * np.pi / np.sqrt(800.0 / 2.0)
    stepper = Newmark(M, C, K, dt=period / 20)
    stepper.initialize(u0=[0.01], v0=[0.3])
    assert relative_energy_drift(stepper) < 1e-9


def test_undamped_cantilever_conserves_energy_over_ten_thousand_steps():
    beam = Cantilever("Hex20", (5, 1, 1))
    u0 = solve_static(beam.K, beam.tip_load([0.0, 0.0, -1.0]), beam.bc)
    stepper = Newmark(beam.M, None, beam.K, dt=1e-4, bc=beam.bc)
    stepper.initialize(u0=u0)
    assert relative_energy_drift(stepper) < 1e-9
    assert np.abs(stepper.u[beam.bc.fixed]).max() == 0.0


def peaks(signal):
    i = np.flatnonzero((signal[1:-1] > signal[:-2]) & (signal[1:-1] >= signal[2:])) + 1
    return signal[i]


def test_damped_single_dof_matches_analytic_logarithmic_decrement():
    m, k, zeta = 2.0, 800.0, 0.05
    omega = np.sqrt(k / m)
    M, C, K = sdof(m, k, 2 * zeta * m * omega)
    stepper = Newmark(M, C, K, dt=2 * np.pi / omega / 400)
    stepper.initialize(u0=[0.01])
    u = np.array([stepper.step()[0] for _ in range(4000)])
    p = peaks(u)
    measured = np.log(p[0] / p[-1]) / (len(p) - 1)
    expected = 2 * np.pi * zeta / np.sqrt(1 - zeta**2)
    assert abs(measured / expected - 1) < 0.01


def test_rayleigh_damped_cantilever_decays_at_the_modal_ratio():
    beam = Cantilever("Hex20", (10, 1, 1), slenderness=20)
    K, M = beam.bc.reduce(beam.K), beam.bc.reduce(beam.M)
    w2, modes = spla.eigsh(K, k=1, M=M, sigma=0.0)
    f1 = np.sqrt(w2[0]) / (2 * np.pi)
    damping = RayleighDamping.from_ratios(0.02, f1, 0.02, 10 * f1)
    assert np.isclose(damping.ratio(f1), 0.02) and np.isclose(damping.ratio(10 * f1), 0.02)
    stepper = Newmark(beam.M, damping.matrix(beam.M, beam.K), beam.K, dt=1 / f1 / 200, bc=beam.bc)
    mode = beam.bc.expand(modes[:, 0])
    stepper.initialize(u0=mode * 1e-3 / beam.tip_deflection(mode))  # tip starts at +1 mm
    tip = np.array([beam.tip_deflection(stepper.step()) for _ in range(2000)])
    p = peaks(tip)
    assert len(p) >= 8
    measured = np.log(p[0] / p[-1]) / (len(p) - 1)
    assert abs(measured / (2 * np.pi * 0.02 / np.sqrt(1 - 0.02**2)) - 1) < 0.01


def test_prescribed_support_motion_drives_the_free_mass():
    # Mass m on a spring k to a support moved as A sin(W t): u = A / (1 - r^2) (sin W t - r sin w t).
    m, k, A, W = 1.0, 400.0, 1e-3, 7.0
    M = sp.diags([1e-3, m]).tocsr()
    K = sp.csr_matrix(k * np.array([[1.0, -1.0], [-1.0, 1.0]]))
    dt = 1e-4
    stepper = Newmark(M, None, K, dt=dt, bc=Dirichlet(2, [0]))
    w, r = np.sqrt(k / m), W / np.sqrt(k / m)
    t = dt * np.arange(1, 5001)
    u = np.array([stepper.step(u_fixed=A * np.sin(W * ti)).copy() for ti in t])
    exact = A / (1 - r**2) * (np.sin(W * t) - r * np.sin(w * t))
    assert np.allclose(u[:, 0], A * np.sin(W * t), atol=1e-15)
    assert np.abs(u[:, 1] - exact).max() < 1e-3 * A


def test_each_initialization_takes_the_consistent_acceleration_of_its_own_state():
    # M a = f - C v - K u on the free DOFs, however often a stepper is started again (a parent restarts
    # its port's stepper at every region switch; the mass factor is kept between starts).
    beam = Cantilever("Hex20", (4, 1, 1))
    M, K = beam.M, beam.K
    stepper = Newmark(M, 0.01 * K, K, dt=1e-3, bc=beam.bc)
    rng = np.random.default_rng(7)
    free = beam.bc.free
    for _ in range(3):
        u, v, f = (rng.standard_normal(M.shape[0]) for _ in range(3))
        u[beam.bc.fixed] = v[beam.bc.fixed] = 0.0
        stepper.initialize(u, v, f)
        rhs = f - 0.01 * K @ v - K @ u
        residual = (M @ stepper.a - rhs)[free]
        assert np.abs(residual).max() <= 1e-12 * np.abs(rhs).max()
        assert np.all(stepper.a[beam.bc.fixed] == 0.0)


def test_nan_load_is_rejected_with_the_dof_named():
    stepper = Newmark(*sdof(), dt=1e-3)
    with pytest.raises(LoadError, match="NaN or Inf.*DOF 0"):
        stepper.step(f=[np.nan])


@pytest.mark.parametrize("dt", [0.0, -1e-3, float("nan"), "1ms"])
def test_bad_time_step_is_rejected(dt):
    with pytest.raises(ModelError, match="time step"):
        Newmark(*sdof(), dt=dt)


def port_block_beam(supported, seed, scale):
    """A slender Hex20 cantilever (clamped, or every DOF free), its Rayleigh damping, the DOFs of two tip
    nodes, and a random symmetric positive definite block on them: dense, and as a sparse matrix on every
    DOF (a port's impedance or spring)."""
    beam = Cantilever("Hex20", (6, 1, 1), slenderness=12)
    if not supported:
        beam.bc = Dirichlet(beam.K.shape[0])
    port = (3 * beam.tip_nodes[:2, None] + np.arange(3)).ravel()
    A = np.random.default_rng(seed).normal(size=(port.size, port.size))
    block = scale * (A @ A.T + np.eye(port.size))
    sparse = sp.lil_matrix(beam.K.shape)
    sparse[np.ix_(port, port)] = block
    return beam, RayleighDamping(alpha=3.0, beta=2e-4), port, block, sparse.tocsr()


@pytest.mark.parametrize("supported", [True, False])
def test_rayleigh_form_steps_as_the_plain_scheme_with_a_remainder_and_moving_supports(supported):
    # C = alpha M + beta K + R, R a dense block on a few DOFs (a port's impedance): the step with one
    # product (K) must equal the plain step with two (C and K), prescribed support motion included;
    # unsupported (every DOF free, as a child region), the step takes its path without indexing
    beam, damping, port, _, R = port_block_beam(supported, seed=4, scale=5.0)
    C = (damping.matrix(beam.M, beam.K) + R).tocsr()
    dt = 2e-4
    plain = Newmark(beam.M, C, beam.K, dt=dt, bc=beam.bc, method="splu-mmd")
    fast = Newmark(beam.M, C, beam.K, dt=dt, bc=beam.bc, method="splu-mmd", rayleigh=(damping.alpha, damping.beta))
    assert fast._rayleigh is not None and fast._rayleigh[2] is not None
    load = beam.tip_load([0.0, 0.0, -0.5])
    for k in range(400):
        support = 1e-4 * np.sin(300.0 * k * dt)  # the clamp shakes along z
        u_fixed = np.zeros(beam.bc.fixed.size)
        u_fixed[2::3] = support
        if not supported:
            u_fixed = None
        plain.step(load, u_fixed)
        fast.step(load, u_fixed)
    scale = np.abs(plain.u).max()
    assert scale > 0
    assert np.abs(fast.u - plain.u).max() <= 1e-10 * scale
    assert np.abs(fast.v - plain.v).max() <= 1e-10 * np.abs(plain.v).max()
    # a remainder as large as C itself: the plain scheme is kept
    assert Newmark(beam.M, C, beam.K, dt=dt, bc=beam.bc, rayleigh=(0.0, 0.0))._rayleigh is None


@pytest.mark.parametrize("supported", [True, False])
@pytest.mark.parametrize("rayleigh", [True, False])
def test_a_spring_block_steps_as_the_spring_in_the_stiffness(supported, rayleigh):
    # a region port's spring (models.norton): a dense block added to K on a few DOFs, kept out of K's product
    beam, damping, port, S, added = port_block_beam(supported, seed=8, scale=1e3)
    rng = np.random.default_rng(9)
    C = damping.matrix(beam.M, beam.K)
    form = (damping.alpha, damping.beta) if rayleigh else None
    dt = 2e-4
    joined = Newmark(beam.M, C, beam.K + added, dt=dt, bc=beam.bc)
    spring = Newmark(beam.M, C, beam.K, dt=dt, bc=beam.bc, rayleigh=form, spring=(port, S))
    assert (spring._rayleigh is not None) == rayleigh
    u0 = 1e-4 * rng.normal(size=beam.K.shape[0])
    u0[beam.bc.fixed] = 0.0
    for s in (joined, spring):
        s.initialize(u0=u0, f0=beam.tip_load([0.0, 0.0, -0.2]))
    assert np.abs(spring.a - joined.a).max() <= 1e-9 * np.abs(joined.a).max()
    load = beam.tip_load([0.0, 0.0, -0.5])
    for k in range(300):
        support = None if not supported else np.full(beam.bc.fixed.size, 1e-4 * np.sin(300.0 * k * dt))
        joined.step(load, support)
        spring.step(load, support)
    assert np.abs(spring.u - joined.u).max() <= 1e-10 * np.abs(joined.u).max()
    assert np.abs(spring.v - joined.v).max() <= 1e-10 * np.abs(joined.v).max()
    # the energy is the body's own, without the spring's
    assert np.isclose(spring.energy()[1], 0.5 * spring.u @ (beam.K @ spring.u), rtol=1e-12)
    with pytest.raises(ModelError, match="spring block's DOFs must be distinct and free"):
        Newmark(beam.M, C, beam.K, dt=dt, bc=Dirichlet(beam.K.shape[0], port[:1]), spring=(port, S))
    with pytest.raises(ModelError, match="k x k on k DOFs"):
        Newmark(beam.M, C, beam.K, dt=dt, spring=(port, S[:2]))


def test_single_precision_products_keep_the_undamped_energy_and_follow_double():
    # float32 products are exact Newmark on matrices perturbed by ~1e-7 (both still symmetric) plus rounding
    # noise: the undamped energy must not drift, and the motion must follow double's closely
    from models.fe import Material, box_mesh, mass, stiffness

    mesh = box_mesh("Hex32", 2, 2, 1, size=(0.04, 0.04, 0.02))
    material = Material(5e3, 0.45, 1000.0)
    K, M = stiffness(mesh, material), mass(mesh, material)
    bc = Dirichlet.faces(mesh, mesh.face_set(lambda x: np.isclose(x[:, 2], 0.0)))
    u0 = np.zeros(mesh.n_dofs)
    u0[2::3] = 1e-3 * mesh.nodes[:, 2] / 0.02  # squeezed along z, zero on the clamped bottom
    runs = {}
    for precision in ("double", "single"):
        s = Newmark(M, None, K, dt=1e-3, bc=bc, method="splu-or-inverse", precision=precision)
        s.initialize(u0=u0)
        energies, states = [], []
        for _ in range(2000):
            s.step()
            energies.append(sum(s.energy()))
            states.append(s.u.copy())
        runs[precision] = (np.array(energies), np.array(states))
    e_single, u_single = runs["single"]
    e_double, u_double = runs["double"]
    assert np.ptp(e_double) <= 1e-10 * e_double[0]
    assert 0 < np.ptp(e_single) <= 1e-4 * e_single[0]  # rounded, and bounded (20,000 steps: 7e-5)
    assert np.abs(u_single - u_double).max() <= 1e-3 * np.abs(u_double).max()  # undamped: measured 1.5e-4


@pytest.mark.parametrize("supported, rayleigh", [(True, False), (True, True), (False, True)])
def test_stepping_several_states_at_once_is_stepping_each(supported, rayleigh):
    # step_columns (a pipelined port's B1: n unit states, one solve with n right-hand sides) must give
    # what step gives for each column, the fixed DOFs held at zero, whatever the damping's form
    beam = Cantilever("Hex20", (4, 1, 1), slenderness=8)
    if not supported:
        beam.bc = Dirichlet(beam.K.shape[0])
    damping = RayleighDamping(alpha=3.0, beta=2e-4)
    C = damping.matrix(beam.M, beam.K)
    stepper = Newmark(beam.M, C, beam.K, dt=1e-3, bc=beam.bc,
                      rayleigh=(damping.alpha, damping.beta) if rayleigh else None)
    assert (stepper._rayleigh is not None) == rayleigh
    rng = np.random.default_rng(7)
    U, V, A, F = (rng.normal(size=(beam.K.shape[0], 3)) for _ in range(4))
    for X in (U, V, A):
        X[beam.bc.fixed] = 0.0
    together = stepper.step_columns(U, V, A, F)
    assert not np.any(stepper.u)  # its own state untouched
    for j in range(3):
        stepper.u, stepper.v, stepper.a = U[:, j].copy(), V[:, j].copy(), A[:, j].copy()
        stepper.step(F[:, j])
        for mine, theirs in zip((stepper.u, stepper.v, stepper.a), together):
            assert np.abs(theirs[:, j] - mine).max() <= 1e-12 * np.abs(mine).max()
