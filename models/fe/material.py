"""Isotropic linear elastic material and Rayleigh damping."""

import math
from dataclasses import dataclass

from models.errors import MaterialError


def _finite(name, value):
    try:
        value = float(value)
    except (TypeError, ValueError):
        raise MaterialError(f"{name} must be a number, got {value!r}") from None
    if not math.isfinite(value):
        raise MaterialError(f"{name} must be finite, got {value}")
    return value


@dataclass(frozen=True)
class Material:
    """Young's modulus E (Pa), Poisson's ratio nu (-1 < nu < 0.5), density rho (kg/m^3)."""

    E: float
    nu: float
    rho: float

    def __post_init__(self):
        E, nu, rho = (_finite(n, getattr(self, n)) for n in ("E", "nu", "rho"))
        if E <= 0:
            raise MaterialError(f"Young's modulus E must be positive, got {E} Pa")
        if not -1.0 < nu < 0.5:
            raise MaterialError(f"Poisson's ratio nu must lie in (-1, 0.5), got {nu}")
        if rho <= 0:
            raise MaterialError(f"density rho must be positive, got {rho} kg/m^3")
        for n, v in (("E", E), ("nu", nu), ("rho", rho)):
            object.__setattr__(self, n, v)

    @property
    def lame(self) -> tuple[float, float]:
        """Lame constants (lambda, mu) in Pa."""
        lam = self.E * self.nu / ((1 + self.nu) * (1 - 2 * self.nu))
        return lam, self.E / (2 * (1 + self.nu))

    @property
    def shear_modulus(self) -> float:
        return self.lame[1]


@dataclass(frozen=True)
class RayleighDamping:
    """C = alpha M + beta K; modal damping ratio zeta(omega) = alpha / (2 omega) + beta omega / 2.

    alpha in 1/s, beta in s.
    """

    alpha: float = 0.0
    beta: float = 0.0

    def __post_init__(self):
        for n in ("alpha", "beta"):
            v = _finite(n, getattr(self, n))
            if v < 0:
                raise MaterialError(f"Rayleigh coefficient {n} must be non-negative, got {v}")
            object.__setattr__(self, n, v)

    @classmethod
    def from_ratios(cls, zeta1: float, f1: float, zeta2: float, f2: float) -> "RayleighDamping":
        """The damping that gives ratio zeta1 at frequency f1 (Hz) and zeta2 at f2."""
        zeta1, f1, zeta2, f2 = (_finite(n, v) for n, v in
                                (("zeta1", zeta1), ("f1", f1), ("zeta2", zeta2), ("f2", f2)))
        if f1 <= 0 or f2 <= 0 or f1 == f2:
            raise MaterialError(f"damping frequencies must be positive and distinct, got {f1} and {f2} Hz")
        if zeta1 < 0 or zeta2 < 0:
            raise MaterialError(f"damping ratios must be non-negative, got {zeta1} and {zeta2}")
        w1, w2 = 2 * math.pi * f1, 2 * math.pi * f2
        det = w2 / w1 - w1 / w2
        alpha = 2 * (zeta1 * w2 - zeta2 * w1) / det
        beta = 2 * (zeta2 / w1 - zeta1 / w2) / det
        if alpha < -1e-15 or beta < -1e-15:
            raise MaterialError(
                f"ratios {zeta1} at {f1} Hz and {zeta2} at {f2} Hz need a negative Rayleigh coefficient")
        return cls(max(alpha, 0.0), max(beta, 0.0))

    def ratio(self, frequency: float) -> float:
        """Modal damping ratio at ``frequency`` (Hz)."""
        w = 2 * math.pi * frequency
        return self.alpha / (2 * w) + self.beta * w / 2

    def matrix(self, M, K):
        """C = alpha M + beta K (sparse if M and K are)."""
        return self.alpha * M + self.beta * K
