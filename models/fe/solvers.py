"""Sparse factorizations behind one interface: factor once, solve many times.

The default was chosen by tests/benchmarks/bench_fe.py (see results/benchmarks/fe.md): cholespy's
sparse Cholesky solves 2-3x faster per step than SuperLU at the paper's sizes, and the dense inverse
(BLAS's symmetric product) faster still on small blocks whose factors are dense anyway (the child
region), so "auto" takes the inverse there and cholespy elsewhere. Where cholespy is not installed (an
FMU on a host with only numpy and scipy), "auto" falls back to "splu-or-inverse": SuperLU with the
minimum-degree ordering on A^T + A (the faster of the two SuperLU orderings measured), or the dense
inverse where SuperLU's factors are dense. The environment
variable NORTON_FACTORIZATION overrides the default (for example to compare methods in a benchmark).
"""

import os

import numpy as np
import scipy.linalg as la
from scipy.linalg import blas
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from models.errors import ModelError

DEFAULT_METHOD = os.environ.get("NORTON_FACTORIZATION", "auto")


class Factorization:
    """A factored square matrix; ``solve(b)`` for b of shape (n,) or (n, k)."""

    def __init__(self, A, method: str):
        self.method = method
        self.shape = A.shape

    def solve(self, b: np.ndarray) -> np.ndarray:
        raise NotImplementedError


class _SuperLU(Factorization):
    def __init__(self, A, method, permc_spec):
        super().__init__(A, method)
        self._lu = spla.splu(sp.csc_matrix(A), permc_spec=permc_spec)

    def solve(self, b):
        return self._lu.solve(np.asarray(b, dtype=float))


class _DenseCholesky(Factorization):
    def __init__(self, A, method):
        super().__init__(A, method)
        self._c = la.cho_factor(A.toarray() if sp.issparse(A) else np.asarray(A), check_finite=False)

    def solve(self, b):
        return la.cho_solve(self._c, np.asarray(b, dtype=float), check_finite=False)


class _DenseInverse(Factorization):
    """A^-1 formed once (A symmetric): a solve is BLAS's symmetric matrix-vector product, which reads
    half the inverse and runs several times faster per entry than SuperLU's triangular solves walk
    their factors. Worth it when those factors are not much sparser than the inverse."""

    def __init__(self, A, method):
        super().__init__(A, method)
        dense = np.array(A.toarray() if sp.issparse(A) else A, dtype=float, order="F")
        factor, info = la.lapack.dpotrf(dense, lower=True, overwrite_a=True, clean=False)
        if info == 0:  # the inverse from the factor in place (a fifth of the work of solving for the identity)
            inverse, info = la.lapack.dpotri(factor, lower=True, overwrite_c=True)
        if info != 0:
            raise la.LinAlgError(f"the matrix is not positive definite (LAPACK info {info})")
        self._inverse = inverse  # its lower triangle, which is what dsymv reads (lower=1 below)
        self._single = None

    def single(self):
        """Solve one right-hand side at a time in single precision (a copy of the inverse in float32, half
        the bytes to read per solve; see PRECISIONS); several at once stay in double."""
        self._single = self._inverse.astype(np.float32, order="F")
        return self

    def solve(self, b):
        b = np.asarray(b, dtype=float)
        if b.ndim == 1:
            if self._single is not None:
                return blas.ssymv(1.0, self._single, b.astype(np.float32), lower=1).astype(float)
            return blas.dsymv(1.0, self._inverse, b, lower=1)
        return blas.dsymm(1.0, self._inverse, b, side=0, lower=1)


def _splu_or_inverse(A, method):
    """SuperLU (minimum degree), or the dense inverse when SuperLU's factors fill more than
    DENSE_FILL of a dense matrix and it is at most DENSE_LIMIT rows: numpy and scipy only, for hosts
    without cholespy (the FMUs). Measured in tests/benchmarks/bench_fe.py (results/benchmarks/fe.md)."""
    n = A.shape[0]
    if n <= DENSE_LIMIT and sp.csr_matrix(A).nnz > DENSE_FILL * n * n:
        return _DenseInverse(A, method)  # the factors hold A's pattern at least: the same choice, no SuperLU
    lu = _SuperLU(A, method, "MMD_AT_PLUS_A")
    if n <= DENSE_LIMIT and lu._lu.L.nnz + lu._lu.U.nnz > DENSE_FILL * n * n:
        return _DenseInverse(A, method)
    return lu


def symmetric_product(A, precision: str = "double"):
    """x -> A x for a sparse A, by BLAS's dense symmetric product where A is symmetric, at most
    DENSE_LIMIT rows and holds more than DENSE_FILL of a dense matrix's entries, else by the sparse
    product. The stiffness of a small block of cubic bricks is about a third full (the child region's:
    103,000 entries in 585 x 585); reading half of it dense is faster than the sparse product's indirection
    (tests/benchmarks/bench_fe.py). ``precision``: see PRECISIONS (the dense product only)."""
    check_precision(precision)
    A = sp.csr_matrix(A)
    n = A.shape[0]
    if n <= DENSE_LIMIT and A.nnz > DENSE_FILL * n * n and abs(A - A.T).max() <= 1e-13 * abs(A).max():
        return _DenseSymmetric(A, np.float32 if precision == "single" else float)
    return A.__matmul__


class _DenseSymmetric:
    def __init__(self, A, dtype=float):
        self._a = np.asfortranarray(A.toarray(), dtype=dtype)
        self._single = dtype == np.float32

    def __call__(self, x):
        if self._single:
            return blas.ssymv(1.0, self._a, x.astype(np.float32)).astype(float)
        return blas.dsymv(1.0, self._a, x)


# Precision of the products a step repeats, where they are dense (the child region's stiffness product
# and its dense-inverse solve). "single" stores those two matrices in float32: half the bytes, so both
# fit in a core's cache together (the child's two take 2.7 MB in double, more than this machine's 2 MB
# L2), at a rounding of about 1e-7 of each product. It equals exact Newmark on mass and stiffness matrices
# perturbed by that much (both stay symmetric) plus rounding noise each step, so it keeps the scheme's
# stability. Measured on the paper's palpation (tests/benchmarks/bench_realtime.py, unit level): rendered
# force within 4e-6 of double's (relative to its peak), 0.29 s per simulated second instead of 0.37.
PRECISIONS = ("double", "single")


def check_precision(precision: str) -> str:
    if precision not in PRECISIONS:
        raise ModelError(f"unknown precision {precision!r}; known: {', '.join(PRECISIONS)}")
    return precision


DENSE_FILL, DENSE_LIMIT = 0.2, 2000


class _Cholespy(Factorization):
    def __init__(self, A, method):
        import cholespy

        super().__init__(A, method)
        A = sp.csr_matrix(A)
        self._solver = cholespy.CholeskySolverD(
            A.shape[0], A.indptr.astype(np.int32), A.indices.astype(np.int32), A.data.astype(float),
            cholespy.MatrixType.CSR)

    def solve(self, b):
        b = np.ascontiguousarray(b, dtype=float)
        x = np.empty_like(b)
        self._solver.solve(b, x)
        return x


class _Pardiso(Factorization):
    def __init__(self, A, method):
        import pypardiso

        super().__init__(A, method)
        self._solver = pypardiso.PyPardisoSolver(mtype=2)  # real symmetric positive definite
        self._A = sp.csr_matrix(sp.triu(A, format="csr"))
        self._solver.factorize(self._A)

    def solve(self, b):
        return self._solver.solve(self._A, np.asarray(b, dtype=float))


# Rows from which the FMUs' choice ("sized") takes cholespy instead of SuperLU. On the large body's coarse
# effective matrix (33,342 free rows, 5.1 million entries; tests/benchmarks/bench_fe.py --large) a cholespy
# solve took 45 ms against SuperLU's 103 ms, for about the same factorization time (21 and 20 s), and the
# coarse step of models/systems/large.toml fell from 125 to 58 ms. At the paper's sizes (below 2,000 rows)
# cholespy made the palpation loop no faster (facade.FMU_FACTORIZATION's note).
LARGE_ROWS = 5000


def _sized(A, method):
    """splu-or-inverse up to LARGE_ROWS rows; cholespy above, where installed (else SuperLU still)."""
    if A.shape[0] > LARGE_ROWS:
        try:
            return _Cholespy(A, "cholespy")
        except ImportError:
            pass
    return _splu_or_inverse(A, "splu-or-inverse")


METHODS = {
    "splu-colamd": lambda A, m: _SuperLU(A, m, "COLAMD"),
    "splu-mmd": lambda A, m: _SuperLU(A, m, "MMD_AT_PLUS_A"),
    "splu-or-inverse": _splu_or_inverse,
    "sized": _sized,
    "dense-cholesky": _DenseCholesky,
    "dense-inverse": _DenseInverse,
    "cholespy": _Cholespy,
    "pardiso": _Pardiso,
}


def _auto(A, method) -> Factorization:
    """The dense inverse where splu-or-inverse takes it (a small block whose factors are dense: its
    symmetric product beats cholespy too, 0.04 against 0.07-0.10 ms on the fine region in bench_fe.py),
    else cholespy, else SuperLU. Deciding costs a SuperLU factorization of each matrix of at most
    DENSE_LIMIT rows and at most DENSE_FILL full, once, at set-up."""
    try:
        import cholespy  # noqa: F401
    except ImportError:
        return _splu_or_inverse(A, "splu-or-inverse")
    if A.shape[0] <= DENSE_LIMIT:
        chosen = _splu_or_inverse(A, "splu-or-inverse")
        if isinstance(chosen, _DenseInverse):
            return chosen
    return _Cholespy(A, "cholespy")


def factorize(A, method: str | None = None, precision: str = "double") -> Factorization:
    """Factor the symmetric positive definite matrix ``A`` with ``method`` (default DEFAULT_METHOD);
    ``precision`` "single" makes a dense inverse solve single vectors in float32 (see PRECISIONS)."""
    check_precision(precision)
    method = method or DEFAULT_METHOD
    if method not in METHODS and method != "auto":
        raise ModelError(f"unknown factorization {method!r}; known: auto, {', '.join(METHODS)}")
    if A.shape[0] != A.shape[1]:
        raise ModelError(f"cannot factor a non-square matrix of shape {A.shape}")
    try:
        factor = _auto(A, method) if method == "auto" else METHODS[method](A, method)
        return factor.single() if precision == "single" and isinstance(factor, _DenseInverse) else factor
    except ImportError as exc:
        raise ModelError(f"factorization {method!r} needs a package that is not installed: {exc}") from None
    except (RuntimeError, ValueError, la.LinAlgError) as exc:  # cholespy says "not positive definite"
        raise ModelError(f"matrix cannot be factored ({exc}): is the body held against rigid motion?") from None
