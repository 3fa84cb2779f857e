"""Gauss-Legendre quadrature on the reference hexahedron [-1, 1]^3."""

from functools import lru_cache

import numpy as np

from models.errors import ModelError


@lru_cache(maxsize=None)
def gauss_legendre_hex(points_per_direction: int) -> tuple[np.ndarray, np.ndarray]:
    """Tensor-product Gauss-Legendre rule.

    A rule of n points per direction integrates polynomials of degree 2n - 1 in each variable exactly.

    Returns:
        points: (n^3, 3) reference coordinates (xi, eta, zeta), xi varying fastest.
        weights: (n^3,) weights summing to 8 (the reference volume).
    """
    n = int(points_per_direction)
    if n < 1 or n != points_per_direction:
        raise ModelError(f"quadrature needs a positive whole number of points, got {points_per_direction!r}")
    x, w = np.polynomial.legendre.leggauss(n)
    zeta, eta, xi = np.meshgrid(x, x, x, indexing="ij")
    points = np.column_stack([xi.ravel(), eta.ravel(), zeta.ravel()])
    weights = np.einsum("i,j,k->ijk", w, w, w).ravel()
    points.setflags(write=False)
    weights.setflags(write=False)
    return points, weights


@lru_cache(maxsize=None)
def gauss_legendre_quad(points_per_direction: int) -> tuple[np.ndarray, np.ndarray]:
    """Tensor-product Gauss-Legendre rule on the reference square [-1, 1]^2 (for face integrals).

    Returns points (n^2, 2) and weights (n^2,) summing to 4.
    """
    x, w = np.polynomial.legendre.leggauss(int(points_per_direction))
    eta, xi = np.meshgrid(x, x, indexing="ij")
    points = np.column_stack([xi.ravel(), eta.ravel()])
    weights = np.outer(w, w).ravel()
    points.setflags(write=False)
    weights.setflags(write=False)
    return points, weights
