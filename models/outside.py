"""The parent without a child region, solved with the whole parent's factor instead of one of its own.

Written by hand: the Woodbury identity applied to the multi-layer mesh's structure (no library offers a
factor "of this one less those elements"). The coarse unit steps the parent without the active region's
elements (K*, M*, C* on the outside nodes), and on a large body factoring that matrix, and its mass
matrix for the consistent start, takes tens of seconds per region, ten times what this builds
(docs/design.md, "Region switching on a large body").

Write X for a matrix of the whole parent (its effective matrix M + gamma H C + beta H^2 K, or its mass
matrix) on its free DOFs, factored once. Its DOFs split into the outside ones, O (the outside nodes'),
and the region's interior ones, I (nodes only the region's elements use). The region's elements add dX,
which lives on I and on the outside DOFs they touch, S (the shared nodes'). The outside matrix is
X* = (X - dX) restricted to O, and since X couples O and I only through dX,

    X* = Sigma - P dS P^T,   Sigma = X_OO - X_OI X_II^-1 X_IO,   dS = dX_SS - dX_SI dX_II^-1 dX_IS,

Sigma being X's Schur complement on O (Sigma^-1 b is X's solve of [b; 0] read on O), dS the region's
own matrix condensed on S, and P picking S out of O. With W = Sigma^-1 P (k solves, k = |S|, the port's
size) and G = P^T W, Woodbury's identity gives

    X*^-1 = Sigma^-1 + W C W^T,   C = (dS^-1 - G)^-1 = dS (I - G dS)^-1,

so X*^-1 b = y + W C y_S with y = Sigma^-1 b (W^T y = y_S: Sigma is symmetric), and X*^-1 P = W (I + C G):
the port's response M~*^-1 L^T, which the provider needs, with no further solve. A solve costs X's
solve and two products with the n x k block W.
"""

import numpy as np
import scipy.linalg as la
import scipy.sparse as sp

from models.errors import ModelError
from models.fe.solvers import Factorization


class OutsideFactor(Factorization):
    """X* = the whole parent's X less a region's elements, on the outside DOFs, from X's factor.

    Args:
        whole: the Factorization of X on ``whole_free``.
        whole_free: the parent DOFs of ``whole``'s unknowns (ascending).
        outside_free: the parent DOFs of this factor's unknowns (ascending, among ``whole_free``); the others
            of ``whole_free`` must be DOFs only the region's elements touch.
        region: the region's elements' contribution dX to X on every parent DOF (sparse, symmetric).
    """

    def __init__(self, whole: Factorization, whole_free, outside_free, region):
        whole_free, outside_free = (np.asarray(x, dtype=np.int64) for x in (whole_free, outside_free))
        self.method, self.shape = "outside", (outside_free.size, outside_free.size)
        position = np.full(region.shape[0], -1, dtype=np.int64)
        position[whole_free] = np.arange(whole_free.size)
        O = position[outside_free]
        if np.any(O < 0):
            raise ModelError("an outside DOF is not among the whole parent's free DOFs")
        inner = np.setdiff1d(np.arange(whole_free.size), O)
        dX = sp.csr_matrix(region)[whole_free][:, whole_free].tocsr()
        touched = np.unique(dX.indices)
        if not np.all(np.isin(inner, touched)):
            raise ModelError("a DOF the outside lacks is not one of the region's: the region does not split "
                             "the whole parent")
        S_whole = np.intersect1d(touched, O)
        dSS = dX[S_whole][:, S_whole].toarray()
        if inner.size:
            dSI, dII = dX[S_whole][:, inner].toarray(), dX[inner][:, inner].toarray()
            dS = dSS - dSI @ la.cho_solve(la.cho_factor(dII), dSI.T)
        else:
            dS = dSS
        in_outside = np.full(whole_free.size, -1, dtype=np.int64)
        in_outside[O] = np.arange(O.size)
        self.S = in_outside[S_whole]  # S's positions among this factor's unknowns
        k = self.S.size
        unit = np.zeros((whole_free.size, k))
        unit[S_whole, np.arange(k)] = 1.0
        self._whole, self._O, self._n_whole = whole, O, whole_free.size
        self.W = whole.solve(unit)[O]  # Sigma^-1 P
        self._G = self.W[self.S]
        self._C = dS @ np.linalg.inv(np.eye(k) - self._G @ dS)

    def solve(self, b):
        b = np.asarray(b, dtype=float)
        full = np.zeros((self._n_whole,) + b.shape[1:])
        full[self._O] = b
        y = self._whole.solve(full)[self._O]
        return y + self.W @ (self._C @ y[self.S])

    def columns(self, positions) -> np.ndarray:
        """X*^-1 e_i for the unknowns ``positions`` (as columns): from W, without a solve, when they are
        S in its order (the port), else solved."""
        positions = np.asarray(positions, dtype=np.int64)
        if np.array_equal(positions, self.S):
            return self.W + self.W @ (self._C @ self._G)
        unit = np.zeros((self.shape[0], positions.size))
        unit[positions, np.arange(positions.size)] = 1.0
        return self.solve(unit)
