"""Dirichlet conditions by partition into free and fixed DOFs; matrices stay sparse."""

import numpy as np
import scipy.sparse as sp

from models.errors import LoadError, MeshError
from models.fe.mesh import FaceSet, Mesh


class Dirichlet:
    """Fixed DOFs of a system with ``n_dofs`` unknowns.

    ``reduce(A)`` gives A_ff, ``lift(A, u_fixed)`` the load A_fc u_c moved to the right-hand side,
    ``expand(u_free, u_fixed)`` the full vector.
    """

    def __init__(self, n_dofs: int, fixed_dofs=()):
        fixed = np.unique(np.asarray(fixed_dofs, dtype=np.int64).ravel())
        if fixed.size and (fixed[0] < 0 or fixed[-1] >= n_dofs):
            raise MeshError(f"fixed DOF {fixed[0] if fixed[0] < 0 else fixed[-1]} outside 0..{n_dofs - 1}")
        self.n_dofs = int(n_dofs)
        self.fixed = fixed
        mask = np.ones(n_dofs, dtype=bool)
        mask[fixed] = False
        self.free = np.flatnonzero(mask)

    @classmethod
    def nodes(cls, mesh: Mesh, nodes, components=(0, 1, 2)) -> "Dirichlet":
        """Fix the given components (0 = x, 1 = y, 2 = z) of ``nodes``."""
        nodes = np.asarray(nodes, dtype=np.int64)
        return cls(mesh.n_dofs, (3 * nodes[:, None] + np.asarray(components)).ravel())

    @classmethod
    def faces(cls, mesh: Mesh, faces: FaceSet, components=(0, 1, 2)) -> "Dirichlet":
        """Fix every node on ``faces``."""
        return cls.nodes(mesh, mesh.face_nodes(faces), components)

    def reduce(self, A: sp.spmatrix) -> sp.csc_matrix:
        A = sp.csr_matrix(A)
        return A[self.free][:, self.free].tocsc()

    def lift(self, A: sp.spmatrix, u_fixed) -> np.ndarray:
        """A_fc u_c: subtract it from the free right-hand side."""
        if u_fixed is None or not self.fixed.size:
            return np.zeros(self.free.size)
        return sp.csr_matrix(A)[self.free][:, self.fixed] @ self.fixed_values(u_fixed)

    def fixed_values(self, u_fixed) -> np.ndarray:
        u = np.broadcast_to(np.asarray(u_fixed, dtype=float), self.fixed.shape)
        if not np.all(np.isfinite(u)):
            raise LoadError("prescribed displacements must be finite")
        return u

    def expand(self, u_free, u_fixed=None) -> np.ndarray:
        u = np.zeros(self.n_dofs)
        u[self.free] = u_free
        if u_fixed is not None:
            u[self.fixed] = self.fixed_values(u_fixed)
        return u


def solve_static(K, f, bc: Dirichlet, u_fixed=None, method=None) -> np.ndarray:
    """Displacements u (n_dofs,) with K u = f on the free DOFs and u = u_fixed on the fixed ones."""
    from models.fe.solvers import factorize

    f = np.asarray(f, dtype=float)
    if not np.all(np.isfinite(f)):
        raise LoadError("load vector contains NaN or Inf")
    rhs = f[bc.free] - bc.lift(K, u_fixed)
    return bc.expand(factorize(bc.reduce(K), method).solve(rhs), u_fixed)
