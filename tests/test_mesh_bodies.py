"""Bodies from mesh files (issue 23): a build configuration names a mesh file (meshio) for the parent,
boxes give its fixed faces and its child regions; the FMUs carry the mesh, and the run is as for a
block. Here a tetrahedral block written to a file stands in for an organ's mesh."""

from pathlib import Path

import numpy as np
import pytest

from fmus.build import build_all, load_config
from models.errors import MeshError, ModelError
from models.fe import box_mesh, write_mesh
from orchestrator.run import read_signals, run_system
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


def _config(folder: Path, text=CONFIG) -> Path:
    write_mesh(box_mesh("Tet4", 4, 4, 2, size=(0.1, 0.08, 0.04)), folder / "block.vtu")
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
])
def test_mesh_body_mistakes_are_named(tmp_path, change, message):
    path = _config(tmp_path, CONFIG.replace(*change))
    with pytest.raises((MeshError, ModelError)) as caught:
        load_config(path)
    assert message in str(caught.value)
