"""The run's figures say what they show: units on the axes, x, y and z for a 3-vector, a long vector as an
image (its legend would overflow), and on every shipped body a deformed picture whose scale is its data's
and whose tick labels do not overlap."""

import json
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]


def test_signal_panels_name_units_components_and_draw_long_vectors_as_an_image(tmp_path, monkeypatch):
    import matplotlib.figure

    from orchestrator.figures import plot_signals

    t = np.linspace(0, 1, 11)
    columns = {"device.rendered_force[1]": t, "device.rendered_force[2]": 2 * t, "device.rendered_force[3]": 3 * t}
    columns.update({f"fine0.field.removed[{i}]": (t > 0.5) * (i % 2) for i in range(1, 13)})
    header = ["time"] + list(columns)
    rows = np.column_stack([t] + list(columns.values()))
    (tmp_path / "signals.csv").write_text(",".join(header) + "\n" + "\n".join(",".join(map(str, r)) for r in rows))
    (tmp_path / "signals.units.json").write_text(json.dumps({"device.rendered_force": "N"}))
    seen = {}

    def capture(fig, path, **kwargs):
        seen["axes"] = [(ax.get_ylabel(), [x.get_text() for x in (ax.get_legend().get_texts() if ax.get_legend() else [])],
                         len(ax.images)) for ax in fig.axes if ax.get_ylabel()]

    monkeypatch.setattr(matplotlib.figure.Figure, "savefig", capture)
    plot_signals(tmp_path)
    force, removed = seen["axes"][0], seen["axes"][1]
    assert force == ("device.rendered_force (N)", ["x", "y", "z"], 0)
    assert removed[0].startswith("fine0.field.removed") and removed[1] == [] and removed[2] == 1  # an image


def test_signals_png_has_a_title_steps_for_integers_and_booleans_and_legends_beside_the_data(tmp_path, monkeypatch):
    import matplotlib.figure

    from orchestrator.figures import plot_signals

    t = np.linspace(0, 1, 11)
    columns = {"device.contact": (t > 0.4).astype(float), "coarse.active_region": np.where(t > 0.6, 1.0, 0.0) - (t < 0.2),
               "device.rendered_force[1]": 0.1 * t, "device.rendered_force[2]": 0.2 * t, "device.rendered_force[3]": t}
    header = ["time"] + list(columns)
    rows = np.column_stack([t] + list(columns.values()))
    (tmp_path / "signals.csv").write_text(",".join(header) + "\n" + "\n".join(",".join(map(str, r)) for r in rows))
    (tmp_path / "signals.types.json").write_text(json.dumps({"device.contact": "Boolean", "coarse.active_region": "Integer",
                                                             "device.rendered_force": "Real"}))
    seen = {}

    def capture(fig, path, **kwargs):
        seen["title"] = fig._suptitle.get_text() if fig._suptitle else ""
        seen["panels"] = {ax.get_ylabel(): ax for ax in fig.axes if ax.get_ylabel()}

    monkeypatch.setattr(matplotlib.figure.Figure, "savefig", capture)
    plot_signals(tmp_path)
    panels = seen["panels"]
    assert seen["title"] == f"{tmp_path.name}: recorded signals over 1 s"
    contact, region, force = panels["device.contact"], panels["coarse.active_region"], panels["device.rendered_force"]
    assert contact.lines[0].get_drawstyle() == "steps-post" and [x.get_text() for x in contact.get_yticklabels()] == ["no", "yes"]
    assert region.lines[0].get_drawstyle() == "steps-post" and [x.get_text() for x in region.get_yticklabels()] == ["-1", "0", "1"]
    assert force.lines[0].get_drawstyle() == "default"  # a float: lines
    anchor = force.get_legend().get_bbox_to_anchor().transformed(force.transAxes.inverted())
    assert anchor.x0 >= 1.0  # the legend sits right of the panel, over none of its data

    # an Integer that stays 0 or 1 is a number, not a yes or no (the active region of a run in one region)
    (tmp_path / "signals.csv").write_text("time,coarse.active_region\n0,0\n0.5,0\n1,1\n")
    plot_signals(tmp_path)
    region = seen["panels"]["coarse.active_region"]
    assert [x.get_text() for x in region.get_yticklabels()] == ["0", "1"]


@pytest.mark.parametrize("body", [None, "medium", "large", "xlarge", "organ"])
def test_deformed_png_on_every_shipped_body_states_its_scale_and_no_tick_labels_overlap(body, tmp_path):
    # a dent of 3 mm on the body's top: the title's largest |u| and the colour bar's top are the nodes' 3 mm
    # (not the faces' means), and no axis has tick labels over each other
    import meshio
    from PIL import Image

    from fmus.build import load_config, write_field_meshes
    from orchestrator.fields import deformed_picture, tick_overlaps

    config = load_config(None if body is None else ROOT / "models" / "bodies" / f"{body}.toml")
    mesh = meshio.read(write_field_meshes(config, tmp_path, "CoarseMesh") / "field.u.vtu")
    p = mesh.points
    peak = p[np.argmax(p[:, 2])]
    u = np.zeros_like(p)
    u[:, 2] = -0.003 * np.exp(-(np.linalg.norm((p - peak)[:, :2], axis=1) / 0.01) ** 2)
    seen = {}

    def inspect(fig, facts):
        seen.update(facts, overlaps=tick_overlaps(fig), title=fig.axes[0].get_title())

    path = deformed_picture(mesh, u, tmp_path / "deformed.png", title=body or "paper", inspect=inspect)
    assert seen["overlaps"] == [], seen["overlaps"]
    assert seen["largest_mm"] == pytest.approx(3.0) and seen["colour_top_mm"] == pytest.approx(3.0)
    scale = "true scale" if seen["exaggeration"] == 1 else f"displacement x{seen['exaggeration']:g}"
    assert f"({scale}, |u| up to 3 mm)" in seen["title"], seen["title"]
    assert Image.open(path).size == (770, 550)
