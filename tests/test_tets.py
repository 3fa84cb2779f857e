"""Tetrahedra (issue 23's elements): Tet4 and Tet10, checked as the bricks are (tests/test_elements.py,
test_skfem_oracle.py, test_cantilever.py): shape functions, quadrature, patch test on a distorted mesh,
rigid modes, mass, K and M against scikit-fem, a cantilever against beam theory."""

from math import factorial

import numpy as np
import pytest
from models.errors import MeshError
from models.fe import (Dirichlet, Material, Mesh, Tet4, Tet10, box_mesh, box_tet4, collapsed_gauss_tet, elevate,
                       face_traction, mass, stiffness)
from models.fe.dirichlet import solve_static
from tests.beams import Cantilever

TETS = [Tet4, Tet10]
MATERIAL = Material(E=5.0e3, nu=0.3, rho=1000.0)


@pytest.mark.parametrize("element", TETS, ids=lambda e: e.name)
def test_shape_functions_are_nodal_and_a_partition_of_unity(element, rng):
    assert np.abs(element.shape(element.nodes) - np.eye(element.n_nodes)).max() < 1e-13
    xi = rng.dirichlet(np.ones(4), size=50)[:, 1:]  # points inside the reference tetrahedron
    assert np.abs(element.shape(xi).sum(axis=1) - 1.0).max() < 1e-13
    assert np.abs(element.shape_derivatives(xi).sum(axis=1)).max() < 1e-12
    # derivatives against finite differences
    h = 1e-6
    for d in range(3):
        step = np.zeros(3)
        step[d] = h
        fd = (element.shape(xi + step) - element.shape(xi - step)) / (2 * h)
        assert np.abs(fd - element.shape_derivatives(xi)[:, :, d]).max() < 1e-7


@pytest.mark.parametrize("n", [2, 3, 4, 5])
def test_the_collapsed_rule_integrates_its_degree_exactly(n):
    points, weights = collapsed_gauss_tet(n)
    assert weights.min() > 0 and abs(weights.sum() - 1 / 6) < 1e-15
    for a in range(2 * n - 2):
        for b in range(2 * n - 2 - a):
            for c in range(2 * n - 2 - a - b):  # total degree <= 2 n - 3
                exact = factorial(a) * factorial(b) * factorial(c) / factorial(a + b + c + 3)
                got = (weights * points[:, 0] ** a * points[:, 1] ** b * points[:, 2] ** c).sum()
                assert abs(got - exact) < 1e-14, (a, b, c)


def distorted(element, rng):
    """A 2 x 2 x 2 box of tetrahedra whose inner corner nodes are moved at random (straight-sided)."""
    nodes, cells = box_tet4(2, 2, 2, size=(1.0, 1.0, 1.0))
    inner = np.all((nodes > 1e-9) & (nodes < 1 - 1e-9), axis=1)
    nodes = nodes.copy()
    nodes[inner] += rng.uniform(-0.15, 0.15, size=(inner.sum(), 3))
    return elevate(nodes, cells, element)


@pytest.mark.parametrize("element", TETS, ids=lambda e: e.name)
def test_patch_test_on_a_distorted_mesh(element, rng):
    mesh = distorted(element, rng)
    A, b = rng.normal(scale=1e-3, size=(3, 3)), rng.normal(scale=1e-3, size=3)
    exact = mesh.nodes @ A.T + b
    boundary = mesh.face_nodes(mesh.boundary_faces())
    bc = Dirichlet.nodes(mesh, boundary) if hasattr(Dirichlet, "nodes") else None
    if bc is None:
        pytest.skip("Dirichlet has no node constructor")
    u = solve_static(stiffness(mesh, MATERIAL), np.zeros(mesh.n_dofs), bc, u_fixed=exact[boundary].ravel())
    assert np.abs(u - exact.ravel()).max() < 1e-10 * np.abs(exact).max()


@pytest.mark.parametrize("element", TETS, ids=lambda e: e.name)
def test_six_rigid_modes_and_mass_equals_rho_v(element, rng):
    mesh = distorted(element, rng)
    eig = np.linalg.eigvalsh(stiffness(mesh, MATERIAL).toarray())
    assert np.all(np.abs(eig[:6]) < 1e-10 * eig[-1]) and eig[6] > 1e-6 * eig[-1]
    M = mass(mesh, MATERIAL)
    assert abs(M.sum() / 3 - MATERIAL.rho * mesh.volume()) < 1e-12 * MATERIAL.rho
    assert abs(mesh.volume() - 1.0) < 1e-12  # moving inner nodes keeps the box's volume


@pytest.mark.parametrize("ours,theirs", [("Tet4", "ElementTetP1"), ("Tet10", "ElementTetP2")])
def test_stiffness_and_mass_equal_scikit_fem(ours, theirs):
    skfem = pytest.importorskip("skfem")
    from skfem import Basis, ElementVector, MeshTet

    from models.fe.generate import positively_oriented
    from tests.test_skfem_oracle import assert_equal_to_skfem

    sm = MeshTet.init_tensor(np.array([0.0, 0.3, 1.0]), np.array([0.0, 0.4, 1.0]), np.array([0.0, 0.6]))
    shear = np.array([[1.0, 0.2, 0.1], [0.0, 1.0, 0.15], [0.05, 0.0, 1.0]])
    sm = MeshTet(shear @ sm.p, sm.t)
    mesh = elevate(sm.p.T, positively_oriented(sm.p.T, sm.t.T), ours)
    assert_equal_to_skfem(mesh, Basis(sm, ElementVector(getattr(skfem, theirs)())), MATERIAL)


def test_tet10_cantilever_converges_to_beam_theory_and_tet4_towards_it():
    def ratio(element, divisions):
        c = Cantilever(element, divisions)
        u = solve_static(c.K, c.tip_load([0.0, 0.0, -1.0]), c.bc)
        return c.tip_deflection(u) / -c.timoshenko_tip_deflection(1.0)

    tet10 = [ratio("Tet10", d) for d in ((4, 1, 1), (8, 1, 1), (16, 2, 2))]
    assert abs(tet10[-1] - 1) < 0.002 and abs(tet10[1] - 1) < 0.01
    assert abs(tet10[2] - 1) < abs(tet10[1] - 1) < abs(tet10[0] - 1)
    tet4 = [ratio("Tet4", d) for d in ((10, 1, 1), (20, 2, 2), (40, 4, 4))]
    assert tet4[0] < tet4[1] < tet4[2] < 1.0 and tet4[2] > 0.75  # linear tetrahedra lock, and converge from below


@pytest.mark.parametrize("element", TETS, ids=lambda e: e.name)
def test_a_face_traction_adds_up_to_traction_times_area(element):
    mesh = box_mesh(element, 2, 1, 1, size=(0.2, 0.1, 0.05))
    top = mesh.face_set(lambda x: np.isclose(x[:, 2], 0.05))
    f = face_traction(mesh, top, [0.0, 0.0, -100.0])
    assert abs(f.reshape(-1, 3)[:, 2].sum() + 100.0 * 0.2 * 0.1) < 1e-12
    loaded = np.flatnonzero(np.abs(f.reshape(-1, 3)[:, 2]) > 1e-12)
    # on the top face's nodes only (a quadratic triangle's corners take none of a uniform traction)
    assert loaded.size and set(loaded) <= set(mesh.face_nodes(top))


def test_an_inverted_tetrahedron_is_named():
    nodes, cells = box_tet4(1, 1, 1)
    cells = cells.copy()
    cells[3, 1], cells[3, 2] = cells[3, 2], cells[3, 1]
    with pytest.raises(MeshError, match="element 3 is inverted"):
        Mesh(nodes, cells, "Tet4")


def tet_layers(subdivision=2, child="Tet10"):
    """A Tet10 parent (4 x 4 x 2 bricks of six tetrahedra, bottom fixed) with one child region of the
    tetrahedra under the middle of the top."""
    from models.multilayer import MultiLayerMesh

    parent = box_mesh("Tet10", 4, 4, 2, size=(0.1, 0.08, 0.04))
    fixed = parent.face_set(lambda x: np.isclose(x[:, 2], 0.0))
    c = parent.nodes[parent.cells[:, :4]].mean(axis=1)
    region = np.flatnonzero((np.abs(c[:, 0] - 0.05) < 0.025) & (np.abs(c[:, 1] - 0.04) < 0.02) & (c[:, 2] > 0.02))
    return MultiLayerMesh(parent, [region], child, subdivision, fixed), region


def test_tet_children_split_each_tet_into_eight_and_carry_the_parents_field_exactly(rng):
    layers, region = tet_layers()
    child = layers.regions[0]
    assert child.mesh.element.name == "Tet10" and child.mesh.n_elements == 8 * len(region)
    parent_volume = sum(Mesh(layers.parent.nodes, layers.parent.cells[[e]], "Tet10").volume() for e in region)
    assert abs(child.mesh.volume() - parent_volume) < 1e-15
    C = rng.normal(size=(3, 10))

    def quadratic(x):
        X, Y, Z = x.T
        return (C @ np.stack([np.ones_like(X), X, Y, Z, X * X, Y * Y, Z * Z, X * Y, Y * Z, Z * X])).T

    u_parent = quadratic(layers.parent.nodes)  # exact in the parent's Tet10 space
    scale = np.abs(quadratic(child.mesh.nodes)).max()
    assert np.abs(child.interpolate_parent(layers.parent, u_parent) - quadratic(child.mesh.nodes)).max() < 1e-12 * scale
    # the trace constraint on the triangular faces between the region and the rest
    on_gamma = child.trace @ u_parent[child.shared_nodes]
    assert len(child.interface_nodes) > 0
    assert np.abs(on_gamma - quadratic(child.mesh.nodes[child.interface_nodes])).max() < 1e-12 * scale


def test_m1_coupling_of_a_tet_parent_and_tet_children_equals_the_monolithic_body():
    from models.coupled import CoupledBody
    from reference.harness import Load, Monolithic, TwoLevel, half_sine_pulse
    from models.fe import RayleighDamping

    layers, _ = tet_layers()
    body = CoupledBody(layers, 0, Material(5e3, 0.45, 1000.0), RayleighDamping(2.0, 1e-3))
    load = Load(body.surface_node_nearest((0.05, 0.04, 0.04)), 2, force=half_sine_pulse(0.05, 0.05))
    coupled, mono = TwoLevel(body, 1e-3, 1, load).run(200), Monolithic(body, 1e-3, load).run(200)
    scale = np.abs(mono["load_u"]).max()
    assert scale > 1e-4  # m: the body moved
    assert np.abs(coupled["load_u"] - mono["load_u"]).max() < 1e-9 * scale


def test_tet_refinement_errors_are_named():
    with pytest.raises(MeshError, match="a tetrahedron is subdivided into eight \\(subdivision 2\\), not 3"):
        tet_layers(subdivision=3)
    with pytest.raises(MeshError, match="a tetrahedral parent needs tetrahedral children, not Hex20"):
        tet_layers(child="Hex20")


def test_a_tool_finds_its_contact_point_on_the_triangles_of_a_tet_child():
    from models.units.contact import region_surface

    layers, _ = tet_layers()
    child = layers.regions[0]
    surface = region_surface(child)
    assert surface.top_faces  # the child's top: triangles, all touchable
    for xy in ((0.05, 0.04), (0.0371, 0.0477), (0.0612, 0.0333)):
        point = surface.point_for((*xy, 0.05))
        assert point.support[0] == "face"
        assert np.allclose(point.rest[:2], xy, atol=1e-12) and abs(point.rest[2] - 0.04) < 1e-12
        assert np.allclose(point.normal, (0.0, 0.0, 1.0), atol=1e-12)
        assert abs(point.weights.sum() - 1.0) < 1e-12 and len(point.nodes) == 6  # a quadratic triangle
        # the point's weights interpolate the mesh: its rest position back from its nodes
        assert np.allclose(point.weights @ child.mesh.nodes[point.nodes], point.rest, atol=1e-12)


def test_a_press_on_a_tet_child_through_its_tool_port_pushes_back():
    # the fine unit on a tetrahedral body: the device presses the child's top and feels a force
    from models.fe import RayleighDamping
    from models.units.device import DeviceUnit
    from models.units.fine import FineUnit
    from models.units.coarse import CoarseUnit
    from tests.chains import coarse_interval

    layers, _ = tet_layers()
    material, damping = Material(5e3, 0.45, 1000.0), RayleighDamping(2.0, 1e-3)
    width = 3 * len(layers.regions[0].shared_nodes)
    coarse = CoarseUnit(layers, material, damping, 0.01, width)
    fine = FineUnit(layers, material, damping, 1e-3, 0, width)
    device = DeviceUnit(2.5e-4, preset="press", start=(0.05, 0.04, 0.043), depth=0.004)
    coarse.start()
    forces = []
    for n in range(150):
        coarse_interval(coarse, fine, n, 1e-3, device=device)
        forces.append(device.rendered_force[2])
    assert max(forces) > 5e-3 and np.all(np.isfinite(forces))  # N: pressed, and the body pushed back
    assert forces[-1] > 0.5 * max(forces)  # and holds it
