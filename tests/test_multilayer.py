"""Multi-layer mesh: subdivision in the parent map, shared nodes, the trace constraint T."""

import numpy as np
import pytest

from models.errors import MeshError
from models.fe import Dirichlet, Material, box_hex8, elevate, gauss_legendre_hex, solve_static, stiffness
from models.multilayer import MultiLayerMesh
from tests.layered import layers

MATERIAL = Material(5e3, 0.45, 1000.0)


def test_paper_region_is_32_cubic_bricks_with_shared_boundary():
    region = layers().regions[0]
    assert region.mesh.element.name == "Hex32" and region.mesh.n_elements == 32
    assert region.mesh.n_nodes == 415  # a 4 x 4 x 2 Hex32 block
    parent = layers().parent
    outside = np.setdiff1d(np.arange(parent.n_elements), region.elements)
    expected = np.intersect1d(np.unique(parent.cells[region.elements]), np.unique(parent.cells[outside]))
    assert np.array_equal(region.shared_nodes, expected)
    # the region's top surface is free: no shared node lies strictly inside it
    x = parent.nodes[region.shared_nodes]
    assert not np.any(np.isclose(x[:, 2], 0.04) & (x[:, 0] > 0.021) & (x[:, 0] < 0.059)
                      & (x[:, 1] > 0.021) & (x[:, 1] < 0.059))
    # interface nodes are exactly the fine nodes on the sides and bottom of the region
    xf = region.mesh.nodes[region.interface_nodes]
    on_gamma = (np.isclose(xf[:, 0], 0.02) | np.isclose(xf[:, 0], 0.06) | np.isclose(xf[:, 1], 0.02)
                | np.isclose(xf[:, 1], 0.06) | np.isclose(xf[:, 2], 0.02))
    assert on_gamma.all()
    assert region.interior_nodes.size + region.interface_nodes.size == region.mesh.n_nodes


@pytest.mark.parametrize("child", ["Hex20", "Hex32"])
def test_trace_reproduces_parent_trace_fields_exactly(child, rng):
    ml = layers(child, 2)
    parent = ml.parent
    for region in ml.regions:
        u_parent = rng.normal(size=(parent.n_nodes, 3))
        exact = region.interpolate_parent(parent, u_parent)[region.interface_nodes]
        assert np.abs(region.trace @ u_parent[region.shared_nodes] - exact).max() < 1e-12 * np.abs(exact).max()
        # a field that is not a parent trace (random on the fine nodes) is not reproduced: T has content
        assert np.linalg.matrix_rank(region.trace.toarray()) == region.shared_nodes.size


def test_rigid_motion_of_shared_nodes_moves_the_child_rigidly(rng):
    region = layers().regions[0]
    omega, shift = rng.normal(size=3) * 1e-2, rng.normal(size=3) * 1e-3
    x_parent = layers().parent.nodes[region.shared_nodes]
    rigid = lambda x: shift + np.cross(omega, x)  # noqa: E731 (small rotation)
    u_interface = region.trace @ rigid(x_parent)
    mesh = region.mesh
    bc = Dirichlet.nodes(mesh, region.interface_nodes)
    u = solve_static(stiffness(mesh, MATERIAL), np.zeros(mesh.n_dofs), bc, u_fixed=u_interface.ravel())
    expected = rigid(mesh.nodes).ravel()
    assert np.abs(u - expected).max() < 1e-10 * np.abs(expected).max()


def curved_parent():
    """A 3 x 3 x 2 Hex20 block whose top mid-edge nodes bulge upwards."""
    nodes, cells = box_hex8(3, 3, 2, size=(0.06, 0.06, 0.04))
    mesh = elevate(nodes, cells, "Hex20")
    bulged = mesh.nodes.copy()
    corners = np.unique(mesh.cells[:, :8])
    top_mid = np.setdiff1d(np.flatnonzero(np.isclose(bulged[:, 2], 0.04)), corners)
    bulged[top_mid, 2] += 0.003
    return type(mesh)(bulged, mesh.cells, mesh.element)


def high_order_volume(mesh, elements=None):
    points, weights = gauss_legendre_hex(8)
    detj = mesh.jacobian_determinants(points)
    if elements is not None:
        detj = detj[elements]
    return float((detj * weights).sum())


@pytest.mark.parametrize("child,n", [("Hex32", 2), ("Hex20", 3)])
def test_curved_parent_gives_curved_child_with_the_same_volume(child, n):
    parent = curved_parent()
    centroids = parent.nodes[parent.cells[:, :8]].mean(1)
    centre = int(np.argmin(np.linalg.norm(centroids - [0.03, 0.03, 0.03], axis=1)))
    ml = MultiLayerMesh(parent, [[centre]], child, n)
    fine = ml.regions[0].mesh
    assert np.isclose(high_order_volume(fine), high_order_volume(parent, [centre]), rtol=1e-12)
    assert np.ptp(fine.nodes[fine.nodes[:, 2] > 0.039, 2]) > 1e-3  # the top is not flat


def test_region_touching_fixed_bottom_fixes_its_fine_nodes():
    nodes, cells = box_hex8(2, 2, 2)
    mesh = elevate(nodes, cells, "Hex20")
    fixed = mesh.face_set(lambda x: np.isclose(x[:, 2], 0.0))
    bottom_corner = int(np.argmin(mesh.nodes[mesh.cells[:, :8]].mean(1).sum(1)))
    region = MultiLayerMesh(mesh, [[bottom_corner]], "Hex32", 2, fixed).regions[0]
    assert region.fixed_nodes.size > 0
    assert np.allclose(region.mesh.nodes[region.fixed_nodes, 2], 0.0)


@pytest.mark.parametrize("regions,message", [
    ([[]], "region 0 has no elements"),
    ([[0, 99]], "region 0 names element outside"),
    ([list(range(8))], "covers the whole parent"),
])
def test_bad_regions(regions, message):
    nodes, cells = box_hex8(2, 2, 2)
    with pytest.raises(MeshError, match=message):
        MultiLayerMesh(elevate(nodes, cells, "Hex20"), regions)


def test_bad_subdivision():
    nodes, cells = box_hex8(2, 1, 1)
    with pytest.raises(MeshError, match="subdivision must be a positive integer"):
        MultiLayerMesh(elevate(nodes, cells, "Hex20"), [[0]], "Hex32", 0)


def test_equal_configurations_share_their_layers_and_others_do_not():
    from models.bodyconfig import BodyConfig

    a, b = BodyConfig(divisions=(4, 4, 2)), BodyConfig(divisions=(4, 4, 2))
    other = BodyConfig(divisions=(4, 4, 2), region_origins=((0, 0), (2, 2)))
    assert a is not b and a.layers() is b.layers()  # made once: the build's facades each have their own copy
    assert other.layers() is not a.layers()
    assert [r.elements.tolist() for r in other.layers().regions] != [r.elements.tolist() for r in a.layers().regions]


def test_a_regions_fine_mesh_is_made_at_its_first_use_and_the_parents_side_needs_none():
    from models.bodyconfig import BodyConfig

    config = BodyConfig(divisions=(4, 4, 2), region_origins=((0, 0), (2, 2)))
    ml = config._make_layers()  # a fresh one: the shared layers may have been used
    assert not any(r.fine_made for r in ml.regions)
    width = config.port_width(ml)  # the parent's side: the port, the hand-over's nodes
    assert width > 0
    assert not any(r.fine_made for r in ml.regions)
    first = ml.regions[1].mesh
    assert [r.fine_made for r in ml.regions] == [False, True]
    assert ml.regions[1].mesh is first  # made once
    fresh = config._make_layers().regions[1]
    assert np.array_equal(fresh.mesh.nodes, first.nodes) and np.array_equal(fresh.trace.toarray(),
                                                                             ml.regions[1].trace.toarray())
    with pytest.raises(AttributeError, match="no attribute 'meshes'"):
        ml.regions[0].meshes
