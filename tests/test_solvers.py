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
