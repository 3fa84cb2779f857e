"""models/systems/cutting.toml as shipped, on the paper's body: the blade cuts region 0, the tool
slides on into region 1 (uncut), and the rendered force there stays smooth and in contact.

Before the children's scheme had numerical dissipation, the switch set off a ring at period 2 fine
steps that lasted to the end of the run: the force swung between 0 and 76 mN and the contact chattered.
"""

from pathlib import Path

import numpy as np
import pytest

from orchestrator.recorders import read_signals
from orchestrator.run import run_system

ROOT = Path(__file__).resolve().parents[1]


def run_cutting(paper, tmp_path, extra=""):
    text = (ROOT / "models" / "systems" / "cutting.toml").read_text()
    for name in ("CoarseMesh", "FineMesh", "HapticDevice", "Cutting"):
        text = text.replace(f'"../../fmus/build/{name}.fmu"', f'"{paper[name]}"')
    if extra:
        text = text.replace("parameters = { region_index = 0 }", f"parameters = {{ region_index = 0, {extra} }}")
        text = text.replace("parameters = { region_index = 1 }", f"parameters = {{ region_index = 1, {extra} }}")
    path = tmp_path / "cutting.toml"
    path.write_text(text)
    header, data = read_signals(run_system(path, out=tmp_path / "out", progress=False) / "signals.csv")
    column = {name: data[:, header.index(name)] for name in ("time", "device.rendered_force[3]",
                                                              "coarse.active_region", "fine0.cut.count")}
    switch = np.flatnonzero(np.diff(column["coarse.active_region"]))[0]
    after = column["time"] > column["time"][switch] + 0.1
    return column, after


def test_after_the_cut_the_uncut_region_renders_a_smooth_force(paper, tmp_path):
    """And its figures (tests/test_run_figures.py's checks): the cut child no longer active at the end has a
    picture of its own, without the elements removed, scaled to what is left."""
    from orchestrator.fields import last_frames
    from tests.test_run_figures import assert_deformed, check_run, drawn_layers

    column, after = run_cutting(paper, tmp_path)
    force = column["device.rendered_force[3]"]
    assert np.nanmax(column["fine0.cut.count"]) > 0  # it cut (empty while fine0 is inactive)
    assert force[after].min() > 0.015  # N: in contact to the end
    assert np.abs(np.diff(force[after])).max() < 0.005  # N between recorded rows (5 ms): no chatter

    folder = tmp_path / "out"
    seen = check_run(folder, ["signals.png", "rates.png", "deformed.png", "deformed.fine0.png"])
    assert_deformed(seen["deformed.png"], drawn_layers(folder))
    mesh, u, t = last_frames(folder / "fields")["fine0.field.u"]
    removed = np.concatenate(mesh.cell_data["removed"]) != 0
    assert removed.any()
    cut = seen["deformed.fine0.png"]
    assert f"{np.count_nonzero(removed)} elements cut away" in cut["title"]
    assert_deformed(cut, [(mesh, u, removed)])


@pytest.mark.slow
def test_on_average_acceleration_the_same_run_chatters(paper, tmp_path):
    column, after = run_cutting(paper, tmp_path, extra="numerical_damping = 0.0")
    force = column["device.rendered_force[3]"]
    assert force[after].min() < 0.005 and np.abs(np.diff(force[after])).max() > 0.03  # N
