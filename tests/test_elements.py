"""Shape functions of every hexahedron: nodal basis, partition of unity, derivatives."""

import numpy as np
import pytest

from models.errors import MeshError
from models.fe import ELEMENTS, element_by_name, gauss_legendre_hex

ELEMENTS_ALL = list(ELEMENTS.values())
NODE_COUNTS = {"Hex8": 8, "Hex20": 20, "Hex27": 27, "Hex32": 32}


@pytest.mark.parametrize("element", ELEMENTS_ALL, ids=lambda e: e.name)
def test_node_count_and_reference_nodes_on_cube(element):
    assert element.n_nodes == NODE_COUNTS[element.name]
    assert np.abs(element.nodes).max() == 1.0
    assert len(np.unique(np.round(element.nodes, 12), axis=0)) == element.n_nodes


@pytest.mark.parametrize("element", ELEMENTS_ALL, ids=lambda e: e.name)
def test_kronecker_delta_at_nodes(element):
    N = element.shape(element.nodes)
    assert np.allclose(N, np.eye(element.n_nodes), atol=1e-12)


@pytest.mark.parametrize("element", ELEMENTS_ALL, ids=lambda e: e.name)
def test_partition_of_unity_and_linear_completeness(element, rng):
    xi = rng.uniform(-1, 1, size=(50, 3))
    N = element.shape(xi)
    assert np.allclose(N.sum(axis=1), 1.0, atol=1e-13)
    # the isoparametric map reproduces the reference coordinates themselves
    assert np.allclose(N @ element.nodes, xi, atol=1e-13)
    dN = element.shape_derivatives(xi)
    assert np.allclose(dN.sum(axis=1), 0.0, atol=1e-12)
    assert np.allclose(np.einsum("qad,ai->qid", dN, element.nodes), np.broadcast_to(np.eye(3), (50, 3, 3)),
                       atol=1e-12)


@pytest.mark.parametrize("element", ELEMENTS_ALL, ids=lambda e: e.name)
def test_derivatives_match_finite_differences(element, rng):
    xi = rng.uniform(-0.9, 0.9, size=(10, 3))
    dN = element.shape_derivatives(xi)
    h = 1e-6
    for d in range(3):
        step = np.zeros(3)
        step[d] = h
        fd = (element.shape(xi + step) - element.shape(xi - step)) / (2 * h)
        assert np.allclose(dN[:, :, d], fd, atol=1e-8)


@pytest.mark.parametrize("element", ELEMENTS_ALL, ids=lambda e: e.name)
def test_face_nodes_lie_on_face_and_trace_is_closed(element, rng):
    face_counts = {"Hex8": 4, "Hex20": 8, "Hex27": 9, "Hex32": 12}
    for face in range(6):
        nodes = element.face_nodes(face)
        assert len(nodes) == face_counts[element.name]
        # on the face, the shape functions of the other nodes vanish: the trace depends on face nodes only
        axis, side = [(0, -1), (0, 1), (1, -1), (1, 1), (2, -1), (2, 1)][face]
        xi = rng.uniform(-1, 1, size=(20, 3))
        xi[:, axis] = side
        others = np.setdiff1d(np.arange(element.n_nodes), nodes)
        assert np.abs(element.shape(xi)[:, others]).max() < 1e-12


def test_hex32_shape_functions_match_the_closed_form():
    # Corner and edge functions of the 32-node cubic serendipity brick (Zienkiewicz & Taylor).
    from models.fe import Hex32

    xi = np.array([[0.3, -0.2, 0.7], [-0.5, 0.1, -0.9]])
    N = Hex32.shape(xi)
    for a, (x0, y0, z0) in enumerate(Hex32.nodes):
        x, y, z = xi.T
        if abs(x0) == abs(y0) == abs(z0) == 1:
            expect = (1 + x * x0) * (1 + y * y0) * (1 + z * z0) * (9 * (x**2 + y**2 + z**2) - 19) / 64
        else:
            (free,) = [d for d, c in enumerate((x0, y0, z0)) if abs(c) < 1]
            s, c = xi[:, free], (x0, y0, z0)[free]
            fixed = [d for d in range(3) if d != free]
            expect = 9 / 64 * (1 - s**2) * (1 + 9 * s * c)
            for d in fixed:
                expect = expect * (1 + xi[:, d] * (x0, y0, z0)[d])
        assert np.allclose(N[:, a], expect, atol=1e-13), a


def test_unknown_element_type_is_named():
    with pytest.raises(MeshError, match="Hex99.*known: Hex8, Hex20, Hex27, Hex32"):
        element_by_name("Hex99")


@pytest.mark.parametrize("n", [1, 2, 3, 4])
def test_gauss_rule_integrates_its_degree_exactly(n):
    points, weights = gauss_legendre_hex(n)
    assert np.isclose(weights.sum(), 8.0)
    even = 2 * n - 2  # highest even degree that n points integrate exactly (2n - 1 is odd)
    integrand = points[:, 0] ** even * points[:, 1] ** even * (1 + points[:, 2]) ** (2 * n - 1)
    exact = (2 / (even + 1)) ** 2 * 2 ** (2 * n) / (2 * n)
    assert np.isclose(weights @ integrand, exact, rtol=1e-13)
    # one degree more is not integrated exactly: the check above is not vacuous
    over = weights @ points[:, 0] ** (2 * n)
    assert not np.isclose(over, 4 * 2 / (2 * n + 1), rtol=1e-10)


@pytest.mark.parametrize("element", ELEMENTS_ALL, ids=lambda e: e.name)
def test_face_polynomials_equal_the_shape_functions_on_each_face(element, rng):
    for face, (axis, side) in enumerate([(0, -1), (0, 1), (1, -1), (1, 1), (2, -1), (2, 1)]):
        exps, B = element.face_polynomial(face)
        xi = rng.uniform(-1, 1, size=(20, 3))
        xi[:, axis] = side
        s, t = (xi[:, d] for d in range(3) if d != axis)
        monomials = s[:, None] ** exps[:, 0] * t[:, None] ** exps[:, 1]
        assert np.abs(monomials @ B - element.shape(xi)).max() < 1e-12
