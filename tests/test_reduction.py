"""The coarse mesh's outside reduced to its lowest modes and the port's static modes (models/reduction.py;
docs/design.md, "A coarse step whose cost does not grow with the parent"): exact in statics, close to the
full outside in dynamics, and kept on disk by a key that changes with anything it depends on."""

import functools

import numpy as np
import pytest

from models.errors import ModelError
from models.fe import Material
from models.fe.solvers import factorize
from models.norton import MeanProvider
from models.reduction import CACHE_ENV, build, cached, key
from models.units.coarse import CoarseUnit
from reference.harness import Load, TwoLevel, smooth_indentation
from reference.schemes import consumer_for
from models.coupled import CoupledBody
from tests.layered import CENTRE_TOP, DAMPED, SOFT_TISSUE, coupled_body, layers

H_FINE = 1e-3


def _outside(body=None):
    body = body or coupled_body()
    system = body.provider
    return body, system, factorize(system.bc.reduce(system.K)).solve


def test_the_basis_is_mass_orthonormal_and_exact_in_statics():
    body, system, solve = _outside()
    basis = build(system, body.port_provider, solve, modes=20)
    T, free = basis.T, system.bc.free
    assert basis.size > body.port_provider.size + 10  # 20 modes and the 135 static modes, less what they share
    assert np.abs(T.T @ (system.M @ T) - np.eye(basis.size)).max() <= 1e-9
    assert np.abs(T.T @ (system.K @ T) - np.diag(basis.stiffness)).max() <= 1e-9 * basis.stiffness.max()
    assert np.all(T[system.bc.fixed] == 0.0)
    assert np.all(np.diff(basis.frequencies) >= 0) and basis.frequencies[0] > 0
    # any port load: the reduced static solution is the full one
    rng = np.random.default_rng(3)
    lam = rng.normal(size=body.port_provider.size)
    f = np.zeros(system.bc.n_dofs)
    f[body.port_provider] = lam
    full = np.zeros(system.bc.n_dofs)
    full[free] = solve(f[free])
    reduced = T @ ((basis.L.T @ lam) / basis.stiffness)
    assert np.abs(reduced - full).max() <= 1e-9 * np.abs(full).max()
    # and so the port's spring, the outside's static stiffness at the port
    H = 10 * H_FINE
    exact = MeanProvider(system.stepper(H), body.port_provider)
    port = MeanProvider(basis.stepper(H), interpolation=basis.L)
    assert np.abs(port.spring - exact.spring).max() <= 1e-9 * np.abs(exact.spring).max()
    # a state in the basis comes back from the projection
    q = rng.normal(size=basis.size)
    assert np.abs(basis.project(basis.physical(q)) - q).max() <= 1e-9 * np.abs(q).max()


@pytest.mark.parametrize("m", [10, 100])
def test_a_slow_press_against_the_reduced_outside_is_the_full_outsides(m):
    body, system, solve = _outside()
    load = Load(body.surface_node_nearest(CENTRE_TOP), 2, displacement=smooth_indentation(2e-3, frequency=2.0))
    n = 1000 // m
    forces = {}
    for modes in (None, 40):
        driver = TwoLevel(body, H_FINE, m, load)
        if modes is not None:  # the provider on the reduced outside, the consumer paired with it
            basis = build(system, body.port_provider, solve, modes)
            driver.provider = MeanProvider(basis.stepper(m * H_FINE), interpolation=basis.L)
            c = body.consumer
            driver.consumer = consumer_for(driver.provider, True, c.M, c.C, c.K, H_FINE, body.port_consumer,
                                           bc=driver.consumer.stepper.bc, rayleigh=c.rayleigh)
        f = []
        for _ in range(n):
            driver.interval()
            f.append(driver.load_force())
        forces[modes] = np.array(f)
    rms = lambda x: np.sqrt(np.mean(x**2))  # noqa: E731
    assert rms(forces[40] - forces[None]) <= 1e-4 * rms(forces[None])  # measured 5.6e-6 (m = 10), 2.0e-6 (100)


def test_the_palpation_on_a_reduced_coarse_mesh_renders_the_full_ones_force_within_a_percent(tmp_path, monkeypatch):
    # the accuracy guard: the demo's press and slide across both regions (a switch), units called directly
    import tests.benchmarks.bench_realtime as bench

    monkeypatch.setenv(CACHE_ENV, str(tmp_path))
    full = bench.unit_run(4000, seconds=3.0)
    monkeypatch.setattr(bench, "CoarseUnit", functools.partial(CoarseUnit, reduction="modal", modes=40))
    reduced = bench.unit_run(4000, seconds=3.0)
    coarse = reduced[3][0]
    assert coarse.basis is not None and coarse.switches == 1
    rms = lambda x: np.sqrt(np.mean(x**2))  # noqa: E731
    error = rms(reduced[1] - full[1]) / rms(full[1])
    assert 0 < error <= 0.01  # measured 4e-4; zero would mean the reduction was not used
    assert np.abs(reduced[1] - full[1]).max() <= 0.02 * np.abs(full[1]).max()  # measured 0.5% at the switch


def test_the_basis_is_kept_on_disk_and_built_again_when_what_it_depends_on_changes(tmp_path):
    body, system, solve = _outside()
    made = []

    def make_solve():
        made.append(1)
        return solve

    first, hit = cached(system, body.port_provider, make_solve, 10, folder=tmp_path)
    assert not hit and len(made) == 1 and len(list(tmp_path.glob("basis-*.npz"))) == 1
    again, hit = cached(system, body.port_provider, make_solve, 10, folder=tmp_path)
    assert hit and len(made) == 1  # read, not built: nothing factored
    assert np.array_equal(again.T, first.T) and np.array_equal(again.stiffness, first.stiffness)
    # another material, another number of modes, another region: another key, built again
    stiffer = CoupledBody(layers(), 0, Material(10e3, 0.45, 1000.0), DAMPED)
    assert key(stiffer.provider, stiffer.port_provider, 10) != key(system, body.port_provider, 10)
    _, hit = cached(stiffer.provider, stiffer.port_provider, lambda: factorize(
        stiffer.provider.bc.reduce(stiffer.provider.K)).solve, 10, folder=tmp_path)
    assert not hit
    assert key(system, body.port_provider, 11) != key(system, body.port_provider, 10)
    other = coupled_body(region=1)
    assert key(other.provider, other.port_provider, 10) != key(system, body.port_provider, 10)
    # a file that cannot be read is built again, and replaced
    for path in tmp_path.glob("basis-*.npz"):
        path.write_bytes(b"not a basis")
    _, hit = cached(system, body.port_provider, make_solve, 10, folder=tmp_path)
    assert not hit and len(made) == 2
    _, hit = cached(system, body.port_provider, make_solve, 10, folder=tmp_path)
    assert hit


def test_caching_off_keeps_nothing(tmp_path, monkeypatch):
    monkeypatch.setenv(CACHE_ENV, "off")
    monkeypatch.chdir(tmp_path)
    body, system, solve = _outside()
    _, hit = cached(system, body.port_provider, lambda: solve, 5)
    _, hit_again = cached(system, body.port_provider, lambda: solve, 5)
    assert not hit and not hit_again and not list(tmp_path.rglob("*.npz"))


def test_a_coarse_unit_refuses_an_unknown_reduction_and_negative_modes():
    with pytest.raises(ModelError, match="reduction must be one of none, modal, got 'fancy'"):
        CoarseUnit(layers(), SOFT_TISSUE, DAMPED, 0.01, 135, reduction="fancy")
    with pytest.raises(ModelError, match="modes must be a whole number of at least 0"):
        CoarseUnit(layers(), SOFT_TISSUE, DAMPED, 0.01, 135, reduction="modal", modes=-1)


def test_the_bases_from_the_whole_parents_factor_are_those_from_each_outsides_own(monkeypatch):
    """outside = "whole" (a large parent): every region's basis is solved through one factor of the whole
    parent's K (models.outside) instead of one of its own outside's: the same basis, up to rounding and the
    sign of each column."""
    monkeypatch.setenv(CACHE_ENV, "off")
    units = {o: CoarseUnit(layers(), SOFT_TISSUE, DAMPED, 0.01, 135, reduction="modal", modes=8, outside=o).prepare()
             for o in ("own", "whole")}
    assert units["whole"]._statics is not None and units["own"]._statics is None  # (each took its own way)
    for region in (0, 1):
        own, whole = (units[o]._bases[region] for o in ("own", "whole"))
        assert np.allclose(whole.stiffness, own.stiffness, rtol=1e-9, atol=1e-9 * own.stiffness.max())
        sign = np.sign(np.einsum("ij,ij->j", own.T, whole.T))
        assert np.abs(whole.T * sign - own.T).max() <= 1e-7 * np.abs(own.T).max()
