"""K and M against scikit-fem, an independent implementation, on the same (affine) mesh."""

import numpy as np
import pytest
from scipy.spatial import cKDTree

skfem = pytest.importorskip("skfem")
from skfem import Basis, BilinearForm, ElementHex1, ElementHex2, ElementHexS2, ElementVector, MeshHex, asm  # noqa: E402
from skfem.helpers import dot  # noqa: E402
from skfem.models.elasticity import linear_elasticity  # noqa: E402

from models.fe import Material, Mesh, elevate, mass, stiffness  # noqa: E402

MATERIAL = Material(E=5.0e3, nu=0.45, rho=1000.0)
# skfem's local corner order (x, y, z bits: 000, 001, 010, 100, 011, 101, 110, 111) in ours (VTK).
SKFEM_TO_VTK = np.array([0, 4, 3, 1, 7, 5, 2, 6])
PAIRS = [("Hex8", ElementHex1), ("Hex20", ElementHexS2), ("Hex27", ElementHex2)]


def skfem_mesh():
    m = MeshHex.init_tensor(np.array([0.0, 0.3, 0.5, 1.0]), np.array([0.0, 0.4, 1.0]), np.array([0.0, 0.25, 0.6]))
    shear = np.array([[1.0, 0.2, 0.1], [0.0, 1.0, 0.15], [0.05, 0.0, 1.0]])
    return MeshHex(shear @ m.p, m.t)


def dof_permutation(basis, mesh: Mesh):
    """ours[perm[k]] is skfem's DOF k."""
    tree = cKDTree(mesh.nodes)
    perm = np.empty(basis.N, dtype=np.int64)
    for component, dofs in enumerate(basis.split_indices()):
        dist, node = tree.query(basis.doflocs[:, dofs].T)
        assert dist.max() < 1e-12
        perm[dofs] = 3 * node + component
    assert len(np.unique(perm)) == basis.N
    return perm


@pytest.mark.parametrize("ours,theirs", PAIRS, ids=[p[0] for p in PAIRS])
def test_stiffness_and_mass_equal_scikit_fem(ours, theirs):
    sm = skfem_mesh()
    corners = sm.t.T[:, np.argsort(SKFEM_TO_VTK)]
    mesh = elevate(sm.p.T, corners, ours)
    assert_equal_to_skfem(mesh, Basis(sm, ElementVector(theirs())), MATERIAL)


def assert_equal_to_skfem(mesh: Mesh, basis, material: Material):
    """Our K and M of ``mesh`` equal scikit-fem's on ``basis`` (the same mesh) to 1e-10."""
    lam, mu = material.lame
    K_ref = asm(linear_elasticity(lam, mu), basis)
    M_ref = asm(BilinearForm(lambda u, v, w: material.rho * dot(u, v)), basis)
    perm = dof_permutation(basis, mesh)
    K = stiffness(mesh, material)[perm][:, perm]
    M = mass(mesh, material)[perm][:, perm]
    assert abs(K - K_ref).max() < 1e-10 * abs(K_ref).max()
    assert abs(M - M_ref).max() < 1e-10 * abs(M_ref).max()


def test_oracle_detects_a_wrong_material():
    # Guard: the comparison is sensitive to a 1% change of E.
    sm = skfem_mesh()
    mesh = elevate(sm.p.T, sm.t.T[:, np.argsort(SKFEM_TO_VTK)], "Hex8")
    basis = Basis(sm, ElementVector(ElementHex1()))
    lam, mu = MATERIAL.lame
    K_ref = asm(linear_elasticity(lam, mu), basis)
    perm = dof_permutation(basis, mesh)
    K = stiffness(mesh, Material(1.01 * MATERIAL.E, MATERIAL.nu, MATERIAL.rho))[perm][:, perm]
    assert abs(K - K_ref).max() > 1e-4 * abs(K_ref).max()
