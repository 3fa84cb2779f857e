"""Bodies from mesh files (issue 23): a build configuration names a mesh file (meshio) for the parent,
boxes give its fixed faces and its child regions; the FMUs carry the mesh, and the run is as for a
block. Here a tetrahedral block written to a file stands in for an organ's mesh."""

from pathlib import Path

import numpy as np
import pytest

from fmus.build import build_all, load_config
from models.errors import MeshError, ModelError
from models.fe import box_mesh, write_mesh
from orchestrator.recorders import read_signals
from orchestrator.run import run_system
from tests.test_run import DEVICE, system_text

CONFIG = """
mesh = "block.vtu"
element = "Tet10"
child_element = "Tet10"
subdivision = 2
fixed_box = [[-1.0, -1.0, -1e-9], [1.0, 1.0, 1e-9]]
region_boxes = [[[0.025, 0.02, 0.02], [0.075, 0.06, 0.05]]]
"""

def _system(fmus) -> str:
    """tests/test_run.py's parent, child and device, the device pressing the middle of the region."""
    paths = {name: fmus / f"{name}.fmu" for name in ("CoarseMesh", "FineMesh", "HapticDevice")}
    start, depth = DEVICE["start"], DEVICE["depth"]
    text = system_text(paths, 0.01, 1.2).replace(
        f'"operator.start" = [{start[0]}, {start[1]}, {start[2]}], "operator.depth" = {depth}',
        '"operator.start" = [0.05, 0.04, 0.043], "operator.depth" = 0.004')
    text = text.replace('signals = ["device.tool.f", "device.tool.position"]',
                        'signals = ["device.rendered_force", "coarse.active_region"]')
    return text.replace('fields = ["coarse.field.u"]', 'fields = ["coarse.field.u", "fine0.field.u"]')


def _config(folder: Path, text=CONFIG, divisions=(4, 4, 2)) -> Path:
    write_mesh(box_mesh("Tet4", *divisions, size=(0.1, 0.08, 0.04)), folder / "block.vtu")
    path = folder / "body.toml"
    path.write_text(text)
    return path


def test_a_tetrahedral_body_from_a_mesh_file_builds_and_is_pressed(tmp_path):
    config = load_config(_config(tmp_path))
    assert config["element"] == "Tet10" and len(config["cells"]) == 6 * 32  # the file's Tet4 cells, as Tet10
    fmus = tmp_path / "fmus"
    build_all(config, fmus, names=["CoarseMesh", "FineMesh", "HapticDevice"], progress=lambda *_: None)
    (tmp_path / "press.toml").write_text(_system(fmus))
    out = run_system(tmp_path / "press.toml", out=tmp_path / "out", progress=False)
    header, data = read_signals(out / "signals.csv")
    force = data[:, header.index("device.rendered_force[3]")]
    assert np.all(np.isfinite(force)) and force.max() > 5e-3  # N: the tetrahedral child pushed back
    assert set(data[1:, header.index("coarse.active_region")]) == {0.0}  # the tool stayed over the region
    u = np.load(out / "fields" / "fine0.field.u.npz")["values"]
    assert u.shape[1] == 3 * config["fine_nodes"] and np.abs(u[-1]).max() > 1e-5  # m: the fine mesh deformed
    assert (out / "deformed.png").is_file() and (out / "fields" / "fine0.field.u.pvd").is_file()


@pytest.mark.parametrize("change, message", [
    (('mesh = "block.vtu"', 'mesh = "nowhere.vtu"'), "nowhere.vtu: no such mesh file"),
    (("fixed_box = [[-1.0, -1.0, -1e-9], [1.0, 1.0, 1e-9]]", "fixed_box = [[2.0, 2.0, 2.0], [3.0, 3.0, 3.0]]"),
     "no boundary face lies wholly in fixed_box"),
    (("region_boxes = [[[0.025, 0.02, 0.02], [0.075, 0.06, 0.05]]]", "region_boxes = [[[1.0, 1.0, 1.0], [2.0, 2.0, 2.0]]]"),
     "region_boxes[0] ([1.0, 1.0, 1.0], [2.0, 2.0, 2.0]) holds no cell centroid"),
    (("region_boxes = [[[0.025, 0.02, 0.02], [0.075, 0.06, 0.05]]]", "region_boxes = []"),
     "give at least one child region"),
    (('child_element = "Tet10"', 'child_element = "Hex20"'), "a tetrahedral parent needs tetrahedral children"),
    # two boxes that meet at x = 5 cm without a cell in common: the hand-over would come past the first's edge
    (("region_boxes = [[[0.025, 0.02, 0.02], [0.075, 0.06, 0.05]]]",
      "region_boxes = [[[0.01, 0.02, 0.02], [0.05, 0.06, 0.05]], [[0.05, 0.02, 0.02], [0.09, 0.06, 0.05]]]"),
     "regions 0 (region_boxes[0]) and 1 (region_boxes[1]) touch along a side without overlapping"),
])
def test_mesh_body_mistakes_are_named(tmp_path, change, message):
    _refused(_config(tmp_path, CONFIG.replace(*change)), message)


def _refused(path, message: str):
    """The build configuration at ``path`` is refused with ``message`` in the error."""
    with pytest.raises((MeshError, ModelError)) as caught:
        load_config(path)
    assert message in str(caught.value)


TWO_REGIONS = CONFIG.replace("region_boxes = [[[0.025, 0.02, 0.02], [0.075, 0.06, 0.05]]]",
                             "region_boxes = [[[0.02, 0.02, 0.02], [0.06, 0.06, 0.05]], [[0.04, 0.02, 0.02], "
                             "[0.08, 0.06, 0.05]]]")


FOLLOWER = """[units.fine]
fmu = "{fmu}"
step = 0.001
parameters = {{ region_index = -1 }}
active_when = "coarse.active_region != -1"

[units.device]"""

FOLLOWER_CONNECTIONS = """[[connections]]
ports = ["coarse.region", "fine.region"]
[[connections]]
ports = ["fine.tool", "device.tool"]
[[connections]]
ports = ["coarse.handover", "fine.handover"]
[[connections]]
ports = ["fine.release", "coarse.release"]
[[connections]]
signal = ["coarse.active_region", "fine.active_region"]
[[connections]]
ports = ["coarse.tool", "device.tool"]
active_when = "coarse.active_region == -1"

[record]"""


def _slide_system(fmus, follow: bool, lazy: bool = False) -> str:
    """models/systems/palpation.toml on these FMUs (two children, one per region), or with one child
    following the active region instead (as models/systems/organ.toml has); ``lazy``: the mesh units
    build each region's matrices at its first switch (prepare = "on_switch")."""
    text = (Path(__file__).resolve().parents[1] / "models" / "systems" / "palpation.toml").read_text()
    for name in ("CoarseMesh", "FineMesh", "HapticDevice"):
        text = text.replace(f"../../fmus/build/{name}.fmu", str(fmus / f"{name}.fmu"))
    text = text.replace("stop_time = 3.0", "stop_time = 2.6")
    text = text.replace('fields = ["coarse.field.u", "fine0.field.u", "fine1.field.u"]', 'fields = ["coarse.field.u"]')
    if follow:
        text = text[:text.index("[units.fine0]")] + FOLLOWER.format(fmu=fmus / "FineMesh.fmu") + text[
            text.index("[units.device]") + len("[units.device]"):]
        text = text[:text.index("[[connections]]")] + FOLLOWER_CONNECTIONS + text[text.index("[record]") + 8:]
    if lazy:
        text = text.replace("region_index = -1 }", 'region_index = -1, prepare = "on_switch" }').replace(
            "step = 0.01\n", 'step = 0.01\nparameters = { prepare = "on_switch" }\n', 1)
        assert text.count("on_switch") == 2
    return text


def test_one_child_following_the_active_region_equals_one_child_per_region(tmp_path):
    """The tetrahedral block (5 x 4 x 2 bricks of six Tet10) with the paper's two overlapping regions,
    the tool pressed and slid across both
    (palpation.toml's operator): one FineMesh with region_index = -1 gives the same signals, to 1e-12,
    as the two FineMesh units of palpation.toml, the switch, hand-over and release included; and so
    does it with every region's matrices built at its first switch (prepare = "on_switch")."""
    config = load_config(_config(tmp_path, TWO_REGIONS, divisions=(5, 4, 2)))  # the paper's regions' bricks
    fmus = tmp_path / "fmus"
    build_all(config, fmus, names=["CoarseMesh", "FineMesh", "HapticDevice"], progress=lambda *_: None)
    runs = {}
    for follow, lazy in ((False, False), (True, False), (True, True)):
        path = tmp_path / f"slide_{follow}_{lazy}.toml"
        path.write_text(_slide_system(fmus, follow, lazy))
        out = run_system(path, out=tmp_path / f"out_{follow}_{lazy}", progress=False)
        runs[follow, lazy] = read_signals(out / "signals.csv")
    (header, fixed), (header_f, followed), (header_l, lazily) = runs[False, False], runs[True, False], runs[True, True]
    assert header == header_f == header_l
    # built at its first switch, a region's matrices are the same: so are the signals
    assert np.abs(lazily - followed).max() <= 1e-12 * max(1.0, np.abs(followed).max())
    region = fixed[:, header.index("coarse.active_region")]
    assert list(np.unique(region)) == [0.0, 1.0] and np.count_nonzero(np.diff(region)) == 1  # one switch
    force = fixed[:, header.index("device.rendered_force[3]")]
    assert force.max() > 0.01  # N: pressing through the switch
    assert np.abs(followed - fixed).max() <= 1e-12 * max(1.0, np.abs(fixed).max())


SETS = """
mesh = "block.inp"
element = "Tet10"
child_element = "Tet10"
fixed_set = "bottom"
region_sets = ["left", "right"]
"""


def _abaqus(folder: Path, text=SETS) -> Path:
    """The 5 x 4 x 2 tetrahedral block as an Abaqus file: element sets "left" and "right" (the cells of
    the paper's two regions), node sets "bottom" (z = 0) and "corner" (one node)."""
    import meshio

    mesh = box_mesh("Tet4", 5, 4, 2, size=(0.1, 0.08, 0.04))
    centroid = mesh.nodes[mesh.cells].mean(axis=1)
    top = centroid[:, 2] > 0.02
    sets = {"left": [np.flatnonzero(top & (centroid[:, 0] > 0.02) & (centroid[:, 0] < 0.06)
                                    & (centroid[:, 1] > 0.02) & (centroid[:, 1] < 0.06))],
            "right": [np.flatnonzero(top & (centroid[:, 0] > 0.04) & (centroid[:, 0] < 0.08)
                                     & (centroid[:, 1] > 0.02) & (centroid[:, 1] < 0.06))]}
    meshio.write(folder / "block.inp", meshio.Mesh(mesh.nodes, [("tetra", mesh.cells)], cell_sets=sets,
                                                   point_sets={"bottom": np.flatnonzero(mesh.nodes[:, 2] == 0),
                                                               "corner": np.array([0])}))
    path = folder / "body.toml"
    path.write_text(text)
    return path


def test_named_sets_of_a_mesh_file_give_the_fixed_faces_and_the_regions(tmp_path):
    """Abaqus element and node sets give the same body as the boxes around them."""
    from models.bodyconfig import BodyConfig

    by_sets = BodyConfig.from_dict(load_config(_abaqus(tmp_path))).layers()
    boxes = TWO_REGIONS.replace('mesh = "block.vtu"', 'mesh = "block.inp"').replace(
        "[[0.02, 0.02, 0.02], [0.06, 0.06, 0.05]]", "[[0.02, 0.02, 0.02], [0.06, 0.06, 0.05]]")
    (tmp_path / "boxes.toml").write_text(boxes)
    by_boxes = BodyConfig.from_dict(load_config(tmp_path / "boxes.toml")).layers()
    assert len(by_sets.regions) == len(by_boxes.regions) == 2
    for a, b in zip(by_sets.regions, by_boxes.regions):
        assert np.array_equal(a.elements, b.elements) and a.mesh.n_elements == 8 * a.elements.size
    assert np.array_equal(by_sets.parent_fixed_nodes(), by_boxes.parent_fixed_nodes())
    assert np.all(by_sets.parent.nodes[by_sets.parent_fixed_nodes(), 2] == 0.0)  # midside nodes too
    assert len(by_sets.fixed_faces) == 2 * 5 * 4  # two triangles per brick face on the bottom


def test_a_gmsh_physical_surface_fixes_exactly_its_faces():
    """The organ sample's physical surface "fixed" holds every face on its flat base and no other."""
    pytest.importorskip("gmsh", reason="gmsh (a test extra) does not load here; .ci/run installs the libraries it links")
    from models.bodyconfig import BodyConfig

    config = load_config(Path(__file__).resolve().parents[1] / "models" / "bodies" / "organ.toml")
    layers = BodyConfig.from_dict(config).layers()
    mesh, fixed = layers.parent, layers.fixed_faces
    loops = np.array(mesh.element.face_corners)
    boundary = mesh.boundary_faces()
    flat = np.abs(mesh.nodes[mesh.cells[boundary.elements[:, None], loops[boundary.faces]], 2]).max(axis=1) < 1e-12
    assert len(fixed) == flat.sum() > 0
    assert {(e, f) for e, f in zip(fixed.elements.tolist(), fixed.faces.tolist())} == {
        (e, f) for e, f in zip(boundary.elements[flat].tolist(), boundary.faces[flat].tolist())}


@pytest.mark.parametrize("change, message", [
    (('fixed_set = "bottom"', 'fixed_set = "floor"'), "fixed_set 'floor': no such set in the file (it has: bottom, "
                                                      "corner, left, right)"),
    (('region_sets = ["left", "right"]', 'region_sets = ["left", "bottom"]'), "region_sets 'bottom': holds no volume "
                                                                             "cells (sets with cells: left, right)"),
    (('region_sets = ["left", "right"]', 'region_sets = ["middle"]'), "region_sets 'middle': no such set"),
    (('region_sets = ["left", "right"]', 'region_sets = "left"'), 'region_sets is a list of set names, e.g. ["left"]'),
    (('region_sets = ["left", "right"]', 'region_sets = ["left"]\nregion_boxes = [[[0, 0, 0], [1, 1, 1]]]'),
     "child regions given 2 ways (region_boxes, region_sets); give one"),
    (('fixed_set = "bottom"', 'fixed_set = "bottom"\nfixed_box = [[0, 0, 0], [1, 1, 0]]'),
     "the fixed faces are given two ways (fixed_box and fixed_set); give one"),
    (('region_sets = ["left", "right"]', 'regions = "everywhere"'), 'regions = "everywhere": the one choice is "auto"'),
    (('fixed_set = "bottom"', 'fixed_set = "corner"'), "no boundary face has all its corners in fixed_set 'corner'"),
    (('mesh = "block.inp"', 'mesh = "block.inp"\nmesh_options = { size = 0.01 }'),
     'mesh_options are for a mesh script (mesh = "script.py"), not a mesh file'),
    (('mesh = "block.inp"', 'mesh = "nowhere.py"'), "nowhere.py: no such mesh script"),
    (('mesh = "block.inp"', 'mesh = "body.toml"\n'), "cannot read as a mesh"),
])
def test_named_set_mistakes_are_named(tmp_path, change, message):
    _refused(_abaqus(tmp_path, SETS.replace(*change)), message)


def test_a_mesh_script_that_cannot_make_a_mesh_is_named(tmp_path):
    (tmp_path / "shape.py").write_text("def build(path):\n    pass\n")
    (tmp_path / "body.toml").write_text('mesh = "shape.py"\nfixed_set = "base"\nregions = "auto"\n')
    with pytest.raises(ModelError, match=r"shape.py: cannot load the mesh script, which must define make\(path"):
        load_config(tmp_path / "body.toml")
    (tmp_path / "shape.py").write_text("def make(path):\n    return path\n")
    (tmp_path / "body.toml").write_text('mesh = "shape.py"\nmesh_options = { size = 1 }\nfixed_set = "base"\n')
    with pytest.raises(ModelError, match=r"make\(\) refused mesh_options \{'size': 1\}"):
        load_config(tmp_path / "body.toml")


def test_file_keys_on_a_block_are_refused():
    from models.bodyconfig import BodyConfig

    with pytest.raises(ModelError, match='fixed_set, regions: only for a body from a mesh file'):
        BodyConfig(fixed_set="base", regions="auto").layers()
