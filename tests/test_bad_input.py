"""Bad input to the FE core gives one clear error naming what is wrong."""

import numpy as np
import pytest

from models.errors import LoadError, MaterialError, MeshError, ModelError
from models.fe import (Dirichlet, Material, Mesh, RayleighDamping, box_hex8, box_mesh, face_traction, point_load,
                       read_mesh, solve_static, stiffness)


def test_all_errors_share_one_family():
    for cls in (LoadError, MaterialError, MeshError):
        assert issubclass(cls, ModelError) and issubclass(cls, ValueError)


@pytest.mark.parametrize("name", ["Hex9", "hex20", "", None, 20])
def test_unknown_element_type(name):
    nodes, cells = box_hex8(1, 1, 1)
    with pytest.raises(MeshError, match="unknown element type"):
        Mesh(nodes, cells, name)


@pytest.mark.parametrize("E", [0.0, -5e3, float("nan"), float("inf")])
def test_non_positive_or_non_finite_young_modulus(E):
    with pytest.raises(MaterialError, match="E must be"):
        Material(E=E, nu=0.3, rho=1000.0)


@pytest.mark.parametrize("nu", [0.5, 0.7, -1.0, -2.0])
def test_poisson_ratio_outside_open_interval(nu):
    with pytest.raises(MaterialError, match=r"nu must lie in \(-1, 0.5\)"):
        Material(E=5e3, nu=nu, rho=1000.0)


def test_non_positive_density_and_non_numeric_input():
    with pytest.raises(MaterialError, match="density"):
        Material(E=5e3, nu=0.3, rho=0.0)
    with pytest.raises(MaterialError, match="must be a number"):
        Material(E="soft", nu=0.3, rho=1000.0)


def test_bad_damping():
    with pytest.raises(MaterialError, match="non-negative"):
        RayleighDamping(alpha=-1.0)
    with pytest.raises(MaterialError, match="distinct"):
        RayleighDamping.from_ratios(0.02, 5.0, 0.02, 5.0)
    with pytest.raises(MaterialError, match="negative Rayleigh"):
        RayleighDamping.from_ratios(0.001, 1.0, 0.5, 1.5)


def test_inverted_element_is_named_by_index():
    nodes, cells = box_hex8(3, 1, 1)
    cells = cells.copy()
    cells[2] = cells[2][[4, 5, 6, 7, 0, 1, 2, 3]]  # top and bottom swapped: mirror image
    with pytest.raises(MeshError, match="element 2 is inverted"):
        Mesh(nodes, cells, "Hex8")


def test_degenerate_element_is_named_by_index():
    nodes, cells = box_hex8(2, 1, 1)
    nodes = nodes.copy()
    nodes[np.isclose(nodes[:, 0], 1.0), 0] = 0.5  # squash element 1 flat onto its neighbour's face
    with pytest.raises(MeshError, match="element 1 is degenerate"):
        Mesh(nodes, cells, "Hex8")


def test_connectivity_errors():
    nodes, cells = box_hex8(1, 1, 1)
    with pytest.raises(MeshError, match=r"shape \(n, 20\)"):
        Mesh(nodes, cells, "Hex20")
    bad = cells.copy()
    bad[0, 3] = 99
    with pytest.raises(MeshError, match="element 0 refers to a node outside"):
        Mesh(nodes, bad, "Hex8")


def test_bad_box_divisions():
    with pytest.raises(MeshError, match="positive integers"):
        box_mesh("Hex20", 0, 1, 1)
    with pytest.raises(MeshError, match="sizes must be positive"):
        box_mesh("Hex20", 1, 1, 1, size=(1.0, -1.0, 1.0))


def test_nan_in_loads():
    mesh = box_mesh("Hex20", 2, 1, 1)
    top = mesh.face_set(lambda x: np.isclose(x[:, 2], 1.0))
    with pytest.raises(LoadError, match="traction"):
        face_traction(mesh, top, [0.0, np.nan, 0.0])
    with pytest.raises(LoadError, match="point load"):
        point_load(mesh, 0, [np.inf, 0.0, 0.0])
    with pytest.raises(LoadError, match="node 10000"):
        point_load(mesh, 10000, [1.0, 0.0, 0.0])
    K = stiffness(mesh, Material(5e3, 0.45, 1000.0))
    bc = Dirichlet.faces(mesh, mesh.face_set(lambda x: np.isclose(x[:, 2], 0.0)))
    f = np.zeros(mesh.n_dofs)
    f[-1] = np.nan
    with pytest.raises(LoadError, match="NaN"):
        solve_static(K, f, bc)


@pytest.mark.parametrize("method", ["auto", "dense-cholesky", "cholespy"])
def test_unsupported_body_is_reported_not_crashed(method):
    mesh = box_mesh("Hex8", 1, 1, 1)
    K = stiffness(mesh, Material(5e3, 0.3, 1000.0))
    with pytest.raises(ModelError, match="rigid motion"):
        solve_static(K, np.ones(mesh.n_dofs), Dirichlet(mesh.n_dofs), method=method)


def test_unknown_factorization():
    with pytest.raises(ModelError, match="unknown factorization 'lu'.*auto, splu-colamd"):
        solve_static(stiffness(box_mesh("Hex8", 1, 1, 1), Material(5e3, 0.3, 1000.0)), np.zeros(24),
                     Dirichlet(24, range(24)), method="lu")


def test_mesh_file_errors(tmp_path):
    with pytest.raises(MeshError, match="no such mesh file"):
        read_mesh(tmp_path / "missing.vtu")
    junk = tmp_path / "junk.vtu"
    junk.write_text("not a mesh")
    with pytest.raises(MeshError, match="cannot read"):
        read_mesh(junk)


@pytest.mark.parametrize("method", ["dense-inverse", "splu-or-inverse"])
def test_a_body_free_to_move_is_refused_by_the_dense_inverse(method):
    mesh = box_mesh("Hex32", 1, 1, 1)  # dense enough for splu-or-inverse to take the inverse
    K = stiffness(mesh, Material(5e3, 0.3, 1000.0))
    with pytest.raises(ModelError, match="rigid motion"):
        solve_static(K, np.ones(mesh.n_dofs), Dirichlet(mesh.n_dofs), method=method)


@pytest.mark.parametrize("given, message", [
    (dict(divisions=(5, 4)), r"divisions must be three whole numbers of bricks > 0 \(x, y, z\), got \[5, 4\]"),
    (dict(size=(0.1, -0.08, 0.04)), r"size must be three lengths > 0"),
    (dict(patch=(2, 0)), r"patch must be two whole numbers"),
    (dict(region_origins=((1, 1), (4, 1))), r"region_origins\[1\] = \[4, 1\]: a 2 x 2 patch starts at whole brick "
                                            r"offsets from 0 to 3 in x"),
])
def test_a_block_configuration_mistake_is_one_message_not_a_traceback_or_a_clipped_region(given, message):
    from models.bodyconfig import BodyConfig

    with pytest.raises(ModelError, match=message):
        BodyConfig(**given)._make_layers()


def test_regions_that_touch_along_a_side_without_overlapping_are_refused_and_others_are_not():
    from models.bodyconfig import BodyConfig

    long = dict(divisions=(8, 4, 2), size=(0.16, 0.08, 0.04))
    with pytest.raises(ModelError, match=r"regions 1 \(region_origins \[2, 1\]\) and 2 \(\[4, 1\]\) touch along a side"):
        BodyConfig(region_origins=((1, 1), (2, 1), (4, 1)), **long)._make_layers()  # the README's example before
    for fine in (((1, 1), (2, 1), (3, 1)), ((1, 1), (2, 1), (5, 1)), ((0, 0), (2, 2))):  # overlap, a gap, a corner
        BodyConfig(region_origins=fine, **long)._make_layers()
