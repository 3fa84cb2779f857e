"""Small dense-matrix helpers the ports use: inverses (a 3 x 3 by its cofactors) and an interpolation
L = S^T P kept factored, with its transpose."""

import math

import numpy as np
import scipy.sparse as sp


def inverse(A) -> np.ndarray:
    """A^-1 of a square matrix; a 3 x 3 (a tool port's Z, every step) by its cofactors, which costs a
    tenth of numpy's general inverse at that size."""
    A = np.asarray(A, dtype=float)
    if A.shape != (3, 3):
        return np.linalg.inv(A)
    rows = inverse3(A.tolist())
    return np.linalg.inv(A) if rows is None else np.array(rows)  # numpy's error for a singular matrix


def inverse3(rows) -> list | None:
    """The inverse of a 3 x 3 matrix given as rows of Python floats, as rows, by its cofactors; None when
    it is singular or not finite."""
    (a, b, c), (d, e, f), (g, h, i) = rows
    co = (e * i - f * h, f * g - d * i, d * h - e * g)
    det = a * co[0] + b * co[1] + c * co[2]
    if not det or not math.isfinite(det):
        return None
    return [[co[0] / det, (c * h - b * i) / det, (b * f - c * e) / det],
            [co[1] / det, (a * i - c * g) / det, (c * d - a * f) / det],
            [co[2] / det, (b * g - a * h) / det, (a * e - b * d) / det]]


class FactoredInterpolation:
    """L = S^T P for a small dense S (k, n) and a sparse P (k, n_dofs): a point on a face is a few
    weights (S) on its nodes' rows (P), which change every step while the face's rows do not. P is kept
    as its nonzero columns, dense, and L = S^T P on those columns is formed per point (once per
    step for a sliding tool, which applies it five times): a sparse product's own overhead was most
    of that cost."""

    def __init__(self, S, P):
        P = sp.csr_matrix(P)
        self.S = S
        self.columns = np.unique(P.indices)
        self.block = P[:, self.columns].toarray()  # (k, len(columns))
        self.shape = (S.shape[1], P.shape[1])

    def with_weights(self, S) -> "FactoredInterpolation":
        """The same rows P under other weights S (a copy sharing P)."""
        other = object.__new__(FactoredInterpolation)
        other.__dict__.update(self.__dict__, S=S, shape=(S.shape[1], self.shape[1]), _L=None)
        return other

    @property
    def dense(self) -> np.ndarray:
        """L on its nonzero columns, (k, len(columns)): S^T P, formed on first use."""
        if getattr(self, "_L", None) is None:
            self._L = self.S.T @ self.block
        return self._L

    def __matmul__(self, x):
        return self.dense @ x[self.columns]

    @property
    def T(self):
        return TransposedInterpolation(self)


class TransposedInterpolation:
    """L^T of a FactoredInterpolation: its product, and its product added in place."""

    def __init__(self, factored):
        self.f = factored

    def __matmul__(self, y):
        out = np.zeros(self.f.shape[1])
        self.add_to(out, y)
        return out

    def add_to(self, out, y):
        """out += L^T y, in place (on L's columns only)."""
        out[self.f.columns] += y @ self.f.dense
