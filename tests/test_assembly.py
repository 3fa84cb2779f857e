"""Stiffness and mass: patch test on distorted meshes, rigid-body modes, total mass."""

import numpy as np
import pytest
import scipy.sparse.linalg as spla

from models.fe import Dirichlet, Material, box_hex8, box_mesh, elevate, mass, solve_static, stiffness
from tests.conftest import ELEMENT_NAMES

MATERIAL = Material(E=2.0e5, nu=0.3, rho=1100.0)


def distorted_mesh(element, rng, n=3, amount=0.2):
    """A box whose interior corner nodes are moved at random; edges stay straight."""
    nodes, cells = box_hex8(n, n, n, size=(1.0, 1.2, 0.8))
    spacing = np.array([1.0, 1.2, 0.8]) / n
    interior = np.all((nodes > 1e-9) & (nodes < np.array([1.0, 1.2, 0.8]) - 1e-9), axis=1)
    nodes = nodes.copy()
    nodes[interior] += rng.uniform(-amount, amount, size=(interior.sum(), 3)) * spacing
    return elevate(nodes, cells, element)


@pytest.mark.parametrize("element", ELEMENT_NAMES)
def test_patch_test_reproduces_linear_field_on_distorted_mesh(element, rng):
    mesh = distorted_mesh(element, rng)
    A = rng.normal(size=(3, 3)) * 1e-3
    c = rng.normal(size=3) * 1e-3
    exact = (mesh.nodes @ A.T + c).ravel()
    lo, hi = mesh.nodes.min(0), mesh.nodes.max(0)
    boundary = mesh.node_set(lambda x: np.any(np.isclose(x, lo) | np.isclose(x, hi), axis=1))
    interior_count = mesh.n_nodes - boundary.size
    assert interior_count > 0
    bc = Dirichlet.nodes(mesh, boundary)
    u = solve_static(stiffness(mesh, MATERIAL), np.zeros(mesh.n_dofs), bc, u_fixed=exact[bc.fixed])
    assert np.abs(u - exact).max() / np.abs(exact).max() < 1e-10


def test_patch_test_fails_for_a_wrong_field(rng):
    # Guard: a quadratic field is not reproduced by Hex8, so the patch check can fail.
    mesh = distorted_mesh("Hex8", rng)
    exact = (1e-3 * mesh.nodes[:, [0]] ** 2 * np.array([1.0, 0.0, 0.0])).ravel()
    lo, hi = mesh.nodes.min(0), mesh.nodes.max(0)
    boundary = mesh.node_set(lambda x: np.any(np.isclose(x, lo) | np.isclose(x, hi), axis=1))
    bc = Dirichlet.nodes(mesh, boundary)
    u = solve_static(stiffness(mesh, MATERIAL), np.zeros(mesh.n_dofs), bc, u_fixed=exact[bc.fixed])
    assert np.abs(u - exact).max() / np.abs(exact).max() > 1e-6


@pytest.mark.parametrize("element", ELEMENT_NAMES)
def test_unconstrained_stiffness_has_six_rigid_body_modes(element, rng):
    mesh = distorted_mesh(element, rng, n=2)
    K = stiffness(mesh, MATERIAL).toarray()
    assert np.allclose(K, K.T, atol=1e-9 * np.abs(K).max())
    eig = np.linalg.eigvalsh(K)
    assert np.sum(np.abs(eig) < 1e-9 * eig.max()) == 6
    assert eig[6] > 1e-6 * eig.max()
    # the null space is the rigid motions: translations and rotations about the centroid
    x = mesh.nodes - mesh.nodes.mean(0)
    for axis in range(3):
        translation = np.zeros((mesh.n_nodes, 3))
        translation[:, axis] = 1.0
        rotation = np.cross(np.eye(3)[axis], x)
        for mode in (translation, rotation):
            assert np.abs(K @ mode.ravel()).max() < 1e-9 * np.abs(K).max()


@pytest.mark.parametrize("element", ELEMENT_NAMES)
def test_mass_sums_to_density_times_volume(element, rng):
    mesh = distorted_mesh(element, rng, n=2)
    M = mass(mesh, MATERIAL)
    volume = 1.0 * 1.2 * 0.8
    assert np.isclose(mesh.volume(), volume, rtol=1e-12)
    for axis in range(3):
        e = np.zeros((mesh.n_nodes, 3))
        e[:, axis] = 1.0
        assert np.isclose(e.ravel() @ M @ e.ravel(), MATERIAL.rho * volume, rtol=1e-12)
    assert np.isclose(M.sum(), 3 * MATERIAL.rho * volume, rtol=1e-12)
    assert spla.eigsh(M, k=1, which="SA", return_eigenvectors=False)[0] > 0


def test_subset_assembly_adds_up_to_the_whole():
    mesh = box_mesh("Hex20", 3, 2, 1)
    left = np.arange(0, 3)
    right = np.arange(3, mesh.n_elements)
    whole = stiffness(mesh, MATERIAL)
    parts = stiffness(mesh, MATERIAL, elements=left) + stiffness(mesh, MATERIAL, elements=right)
    assert abs(whole - parts).max() < 1e-12 * abs(whole).max()


def test_stiffness_and_mass_in_one_pass_are_the_two_apart_and_the_mass_stores_no_zeros():
    from models.fe import Material, box_mesh, mass, stiffness
    from models.fe.assembly import stiffness_and_mass

    mesh, material = box_mesh("Hex20", 2, 2, 1), Material(E=5e3, nu=0.45, rho=1000.0)
    K, M = stiffness_and_mass(mesh, material)
    assert abs(K - stiffness(mesh, material)).max() == 0.0 and abs(M - mass(mesh, material)).max() == 0.0
    assert M.nnz == 3 * len({(a, b) for cell in mesh.cells.tolist() for a in cell for b in cell})  # equal components
    assert abs(M - M.T).max() <= 1e-15 * abs(M).max() * 10 and np.all(M.diagonal() > 0)  # (as before: rounding)
