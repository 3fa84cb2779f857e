"""Every factorization behind models.fe.solvers gives the same solution."""

import importlib.util

import numpy as np
import pytest

from models.fe import Dirichlet, Material, box_mesh, mass, stiffness
from models.fe.solvers import METHODS, factorize

OPTIONAL = {"cholespy": "cholespy", "pardiso": "pypardiso"}


@pytest.mark.parametrize("method", ["auto", *METHODS])
def test_factorizations_agree(method):
    if method in OPTIONAL and importlib.util.find_spec(OPTIONAL[method]) is None:
        pytest.skip(f"{OPTIONAL[method]} is an optional benchmark dependency")
    mesh = box_mesh("Hex20", 3, 2, 2, size=(0.06, 0.04, 0.04))
    material = Material(5e3, 0.45, 1000.0)
    K, M = stiffness(mesh, material), mass(mesh, material)
    bc = Dirichlet.faces(mesh, mesh.face_set(lambda x: np.isclose(x[:, 2], 0.0)))
    A = bc.reduce(M + 0.25e-6 * K)
    B = np.random.default_rng(1).normal(size=(A.shape[0], 3))
    for b in (B[:, 0], B):
        x = factorize(A, method).solve(b)
        assert x.shape == b.shape
        assert np.linalg.norm(A @ x - b) <= 1e-12 * np.linalg.norm(b)


def test_splu_or_inverse_takes_the_inverse_only_where_the_factors_are_dense():
    # a 3-D block of Hex32 couples most DOFs with most others (its factors are over half full); a long
    # chain of springs couples each DOF with two neighbours only
    mesh = box_mesh("Hex32", 2, 2, 2, size=(0.04, 0.04, 0.04))
    material = Material(5e3, 0.45, 1000.0)
    block = (mass(mesh, material) + 0.25e-6 * stiffness(mesh, material)).tocsr()
    n = 2000
    import scipy.sparse as sp

    chain = sp.diags([np.full(n - 1, -1.0), np.full(n, 2.5), np.full(n - 1, -1.0)], [-1, 0, 1], format="csr")
    for A, kind in ((block, "_DenseInverse"), (chain, "_SuperLU")):
        f = factorize(A, "splu-or-inverse")
        assert type(f).__name__ == kind
        b = np.arange(A.shape[0], dtype=float)
        assert np.linalg.norm(A @ f.solve(b) - b) <= 1e-12 * np.linalg.norm(b)


def test_a_matrix_already_dense_enough_takes_the_inverse_without_a_superlu_factorization(monkeypatch):
    # SuperLU's factors hold A's pattern at least, so a block more than DENSE_FILL full needs no
    # factorization to be judged (a child's factor is rebuilt whenever the parent's impedance changes)
    import models.fe.solvers as solvers

    mesh = box_mesh("Hex32", 2, 2, 1, size=(0.04, 0.04, 0.02))
    material = Material(5e3, 0.45, 1000.0)
    block = (mass(mesh, material) + 0.25e-6 * stiffness(mesh, material)).tocsr()
    assert block.nnz > solvers.DENSE_FILL * block.shape[0] ** 2

    def refuse(*args):
        raise AssertionError("SuperLU was called")

    monkeypatch.setattr(solvers, "_SuperLU", refuse)
    f = factorize(block, "splu-or-inverse")
    assert type(f).__name__ == "_DenseInverse"
    b = np.arange(block.shape[0], dtype=float)
    assert np.linalg.norm(block @ f.solve(b) - b) <= 1e-12 * np.linalg.norm(b)


def test_symmetric_product_goes_dense_only_for_small_full_symmetric_matrices():
    import scipy.sparse as sp

    from models.fe.solvers import symmetric_product

    mesh = box_mesh("Hex32", 2, 2, 1, size=(0.04, 0.04, 0.02))
    K = stiffness(mesh, Material(5e3, 0.45, 1000.0)).tocsr()  # a third full, symmetric
    rng = np.random.default_rng(2)
    skew = K + sp.random(*K.shape, density=0.3, random_state=3, format="csr")  # as full, not symmetric
    chain = sp.diags([np.full(99, -1.0), np.full(100, 2.0), np.full(99, -1.0)], [-1, 0, 1], format="csr")
    for A, dense in ((K, True), (skew, False), (chain, False)):
        x = rng.normal(size=A.shape[0])
        product = symmetric_product(A)
        assert (type(product).__name__ == "_DenseSymmetric") == dense
        assert np.abs(product(x) - A @ x).max() <= 1e-12 * np.abs(A @ x).max()


def test_single_precision_keeps_float32_copies_and_rounds_each_product_by_about_1e_7():
    import scipy.sparse as sp

    from models.errors import ModelError
    from models.fe.solvers import symmetric_product

    mesh = box_mesh("Hex32", 2, 2, 1, size=(0.04, 0.04, 0.02))
    material = Material(5e3, 0.45, 1000.0)
    K = stiffness(mesh, material).tocsr()
    A = (mass(mesh, material) + 0.25e-6 * K).tocsr()
    rng = np.random.default_rng(5)
    b, B = rng.normal(size=A.shape[0]), rng.normal(size=(A.shape[0], 4))
    f = factorize(A, "splu-or-inverse", "single")
    assert f._single.dtype == np.float32
    exact = np.linalg.solve(A.toarray(), b)
    x = f.solve(b)
    assert x.dtype == float and 1e-10 < np.abs(x - exact).max() / np.abs(exact).max() < 1e-5  # single, not double
    assert np.linalg.norm(A @ f.solve(B) - B) <= 1e-12 * np.linalg.norm(B)  # several at once: double
    product = symmetric_product(K, "single")
    y = product(b)
    assert y.dtype == float and 1e-10 < np.abs(y - K @ b).max() / np.abs(K @ b).max() < 1e-5
    assert type(factorize(sp.identity(50, format="csr") * 2.0, "splu-mmd", "single")).__name__ == "_SuperLU"
    with pytest.raises(ModelError, match="unknown precision"):
        factorize(A, "splu-or-inverse", "half")


def test_the_fmus_choice_takes_cholespy_only_above_large_rows(monkeypatch):
    import scipy.sparse as sp

    import models.fe.solvers as solvers

    n = 3000
    chain = sp.diags([np.full(n - 1, -1.0), np.full(n, 2.5), np.full(n - 1, -1.0)], [-1, 0, 1], format="csr")
    b = np.arange(n, dtype=float)
    expected = "_Cholespy" if importlib.util.find_spec("cholespy") else "_SuperLU"
    for rows, kind in ((n, "_SuperLU"), (n - 1, expected)):  # at LARGE_ROWS itself, SuperLU
        monkeypatch.setattr(solvers, "LARGE_ROWS", rows)
        f = factorize(chain, "sized")
        assert type(f).__name__ == kind
        assert np.linalg.norm(chain @ f.solve(b) - b) <= 1e-12 * np.linalg.norm(b)
