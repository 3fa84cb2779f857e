"""The run's figures say what they show: units on the axes, x, y and z for a 3-vector, and a long
vector as an image (its legend would overflow)."""

import json

import numpy as np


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
