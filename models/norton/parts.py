"""What both sides of a Norton port share: the modes and schemes, and the matrix helpers (inverses, a
factored interpolation, the port's spring and damper, the port DOFs' check)."""

import math

import numpy as np
import scipy.sparse as sp

from models.errors import ModelError
from models.newmark import Newmark

MODES = ("dynamic", "static-diagonal", "static-schur")
SCHEMES = ("mean", "end")
REGION_SCHEME = "mean"  # the coarse-to-fine region port's scheme (the tool port keeps "end")
DRIFT_GAIN = 0.3  # the "end" scheme's drift correction
ENERGY_CAP = 0.01  # the "mean" consumer's reserve: at most this fraction of its own energy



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
        return _Transposed(self)


class _Transposed:
    def __init__(self, factored):
        self.f = factored

    def __matmul__(self, y):
        out = np.zeros(self.f.shape[1])
        self.add_to(out, y)
        return out

    def add_to(self, out, y):
        """out += L^T y, in place (on L's columns only)."""
        out[self.f.columns] += y @ self.f.dense


def spring_from_flexibility(flexibility) -> np.ndarray:
    """S = (L K^-1 L^T)^-1 from the flexibility L K^-1 L^T, made exactly symmetric."""
    S = np.linalg.inv(np.asarray(flexibility, dtype=float))
    return 0.5 * (S + S.T)


def port_damper(Z, spring, H) -> np.ndarray:
    """The damper a consumer keeps beside the spring S: Z - H S / 2 (docs/design.md, "The port's spring").
    Positive semidefinite when S is the provider's static stiffness; a clear error when it is not (a spring
    stiffer than the provider's impedance allows), beyond rounding."""
    Z, S = np.asarray(Z, dtype=float), np.asarray(spring, dtype=float)
    if Z.shape != S.shape:
        raise ModelError(f"the port spring is {S.shape[0]} x {S.shape[1]}, its impedance {Z.shape[0]} x {Z.shape[1]}")
    if not (isinstance(H, (int, float)) and math.isfinite(H) and H > 0):
        raise ModelError(f"a port spring needs the provider's step H > 0, got {H!r}")
    damper = Z - 0.5 * H * S
    damper = 0.5 * (damper + damper.T)
    if Z.size:
        low, scale = np.linalg.eigvalsh(damper)[0], np.abs(np.linalg.eigvalsh(0.5 * (Z + Z.T))).max()
        if low < -1e-9 * scale:
            raise ModelError(f"the port spring is stiffer than the impedance allows at H = {H:g} s: Z - H S / 2 has "
                             f"the eigenvalue {low:.3g} N s/m (the spring must be the provider's static stiffness)")
    return damper


def _check_port(stepper: Newmark, port_dofs) -> np.ndarray:
    port = np.asarray(port_dofs, dtype=np.int64)
    if port.ndim != 1 or not port.size:
        raise ModelError("a port needs at least one DOF")
    if len(np.unique(port)) != port.size:
        raise ModelError("a port lists a DOF twice")
    if np.isin(port, stepper.bc.fixed).any():
        raise ModelError(f"port DOF {port[np.isin(port, stepper.bc.fixed)][0]} is fixed; ports join free DOFs")
    return port
