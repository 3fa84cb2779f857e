"""Meshes to and from files through meshio, and node and face sets."""

import numpy as np
import pytest

from models.fe import Material, box_hex8, box_mesh, elevate, read_mesh, stiffness, write_mesh
from tests.test_assembly import distorted_mesh

MATERIAL = Material(5e3, 0.45, 1000.0)


FORMATS = [(".vtu", None), (".vtk", None), (".inp", None), (".msh", "gmsh")]
# Abaqus has no 27-node brick: see test_format_without_the_cell_type.
ROUND_TRIPS = [(e, *f) for e in ("Hex8", "Hex20", "Hex27") for f in FORMATS if (e, f[0]) != ("Hex27", ".inp")]


@pytest.mark.parametrize("element,suffix,file_format", ROUND_TRIPS)
def test_round_trip_keeps_the_stiffness(element, suffix, file_format, rng, tmp_path):
    mesh = distorted_mesh(element, rng, n=2)
    path = tmp_path / f"body{suffix}"
    write_mesh(mesh, path, file_format=file_format)
    back = read_mesh(path, file_format=file_format)
    assert back.element is mesh.element
    K0, K1 = stiffness(mesh, MATERIAL), stiffness(back, MATERIAL)
    assert abs(K0 - K1).max() < 1e-12 * abs(K0).max()


def test_hex8_file_read_as_hex32_equals_elevation(rng, tmp_path):
    nodes, cells = box_hex8(2, 2, 1, size=(0.1, 0.08, 0.04))
    path = tmp_path / "coarse.vtu"
    write_mesh(elevate(nodes, cells, "Hex8"), path)
    mesh = read_mesh(path, element="Hex32")
    ref = elevate(nodes, cells, "Hex32")
    assert mesh.element.name == "Hex32" and mesh.n_nodes == ref.n_nodes
    assert np.allclose(mesh.nodes, ref.nodes) and np.array_equal(mesh.cells, ref.cells)


def test_unused_points_are_dropped(tmp_path):
    import meshio

    nodes, cells = box_hex8(1, 1, 1)
    extra = np.vstack([nodes, [[5.0, 5.0, 5.0]]])
    meshio.write(tmp_path / "extra.vtu", meshio.Mesh(extra, [("hexahedron", cells), ("vertex", [[8]])]))
    mesh = read_mesh(tmp_path / "extra.vtu")
    assert mesh.n_nodes == 8


def test_file_without_volume_cells_is_rejected(tmp_path):
    import meshio

    from models.errors import MeshError

    meshio.write(tmp_path / "skin.vtu", meshio.Mesh(np.eye(4, 3), [("triangle", [[0, 1, 2], [0, 2, 3]])]))
    with pytest.raises(MeshError, match="no volume cells \\(found triangle\\): a body needs hexahedra or tetrahedra"):
        read_mesh(tmp_path / "skin.vtu")


@pytest.mark.parametrize("element", ["Tet4", "Tet10"])
def test_tetrahedra_round_trip_and_tet10_is_made_from_tet4(element, tmp_path):
    from models.fe import box_mesh, stiffness

    mesh = box_mesh(element, 2, 1, 1, size=(0.2, 0.1, 0.05))
    write_mesh(mesh, tmp_path / "tets.vtu")
    back = read_mesh(tmp_path / "tets.vtu")
    assert back.element.name == element and np.array_equal(back.cells, mesh.cells)
    K0, K1 = stiffness(mesh, MATERIAL), stiffness(back, MATERIAL)
    assert abs(K0 - K1).max() < 1e-12 * abs(K0).max()
    if element == "Tet4":
        made = read_mesh(tmp_path / "tets.vtu", element="Tet10")
        assert made.element.name == "Tet10" and abs(made.volume() - 0.2 * 0.1 * 0.05) < 1e-15


def test_mixed_unsupported_and_inverted_cells_are_named(tmp_path):
    import meshio

    from models.errors import MeshError

    points = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1], [1, 1, 1], [1, 1, 0]], dtype=float)
    meshio.write(tmp_path / "mixed.vtu", meshio.Mesh(points, [("tetra", [[0, 1, 2, 3]]),
                                                              ("wedge", [[0, 1, 2, 3, 4, 5]])]))
    with pytest.raises(MeshError, match="cells of tetra, wedge \\(wedge not supported\\)"):
        read_mesh(tmp_path / "mixed.vtu")
    meshio.write(tmp_path / "inverted.vtu", meshio.Mesh(points[:4], [("tetra", [[0, 2, 1, 3]])]))
    with pytest.raises(MeshError, match="inverted.vtu: element 0 is inverted"):
        read_mesh(tmp_path / "inverted.vtu")
    meshio.write(tmp_path / "tet.vtu", meshio.Mesh(points[:4], [("tetra", [[0, 1, 2, 3]])]))
    with pytest.raises(MeshError, match="a Hex20 mesh cannot be made from Tet4 cells"):
        read_mesh(tmp_path / "tet.vtu", element="Hex20")


def test_hex32_is_written_over_its_corners_with_all_point_data(tmp_path):
    mesh = box_mesh("Hex32", 2, 1, 1)
    u = np.arange(mesh.n_dofs, dtype=float).reshape(-1, 3)
    write_mesh(mesh, tmp_path / "fine.vtu", point_data={"u": u})
    import meshio

    data = meshio.read(tmp_path / "fine.vtu")
    assert data.cells[0].type == "hexahedron" and len(data.points) == mesh.n_nodes
    assert np.allclose(data.point_data["u"], u)


def test_node_and_face_sets():
    mesh = box_mesh("Hex20", 3, 2, 2, size=(3.0, 2.0, 2.0))
    bottom = mesh.face_set(lambda x: np.isclose(x[:, 2], 0.0))
    assert len(bottom) == 6
    assert np.all(bottom.faces == 4)  # -z
    nodes = mesh.face_nodes(bottom)
    assert len(nodes) == (7 * 5 - 3 * 2)  # Hex20 surface lattice without face centres
    assert np.allclose(mesh.nodes[nodes, 2], 0.0)
    assert len(mesh.boundary_faces()) == 2 * (6 + 6 + 4)
    corner = mesh.node_set(lambda x: np.all(np.isclose(x, 0.0), axis=1))
    assert corner.tolist() == [0]


def test_format_without_the_cell_type(tmp_path):
    from models.errors import MeshError

    with pytest.raises(MeshError, match="cannot hold Hex27"):
        write_mesh(box_mesh("Hex27", 1, 1, 1), tmp_path / "body.inp")
