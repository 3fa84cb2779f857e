"""Gauss-Legendre quadrature on the reference hexahedron [-1, 1]^3, and a collapsed (Duffy) rule on the
reference tetrahedron."""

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


@lru_cache(maxsize=None)
def collapsed_gauss_tet(points_per_direction: int) -> tuple[np.ndarray, np.ndarray]:
    """A rule on the reference tetrahedron (0,0,0), (1,0,0), (0,1,0), (0,0,1): the cube [0, 1]^3 mapped by
    x = u, y = v (1 - u), z = w (1 - u) (1 - v), whose Jacobian is (1 - u)^2 (1 - v), with n Gauss-Legendre
    points per direction. Positive weights summing to 1/6; polynomials of total degree up to 2 n - 3 are
    integrated exactly (the Jacobian takes three of u's degrees). Written by hand: numpy has the 1-D
    rule, and this is three lines on top of it."""
    n = int(points_per_direction)
    if n < 1 or n != points_per_direction:
        raise ModelError(f"quadrature needs a positive whole number of points, got {points_per_direction!r}")
    x, w = np.polynomial.legendre.leggauss(n)
    x, w = 0.5 * (x + 1.0), 0.5 * w  # on [0, 1]
    u, v, t = (a.ravel() for a in np.meshgrid(x, x, x, indexing="ij"))
    wu, wv, wt = (a.ravel() for a in np.meshgrid(w, w, w, indexing="ij"))
    points = np.column_stack([u, v * (1 - u), t * (1 - u) * (1 - v)])
    weights = wu * wv * wt * (1 - u) ** 2 * (1 - v)
    points.setflags(write=False)
    weights.setflags(write=False)
    return points, weights


@lru_cache(maxsize=None)
def collapsed_gauss_triangle(points_per_direction: int) -> tuple[np.ndarray, np.ndarray]:
    """A rule on the reference triangle (0,0), (1,0), (0,1): the square [0, 1]^2 mapped by s = a,
    t = b (1 - a) (Jacobian 1 - a); weights sum to 1/2, total degree 2 n - 2 exact (for face loads on
    tetrahedra)."""
    x, w = np.polynomial.legendre.leggauss(int(points_per_direction))
    x, w = 0.5 * (x + 1.0), 0.5 * w
    a, b = (v.ravel() for v in np.meshgrid(x, x, indexing="ij"))
    wa, wb = (v.ravel() for v in np.meshgrid(w, w, indexing="ij"))
    points = np.column_stack([a, b * (1 - a)])
    weights = wa * wb * (1 - a)
    points.setflags(write=False)
    weights.setflags(write=False)
    return points, weights
