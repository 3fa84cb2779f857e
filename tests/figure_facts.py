"""What a drawn figure shows, read from matplotlib's objects as it is saved: its title, its panels' axis
labels, its colour bars' ranges, its legends' places, the tick labels that overlap, its size in pixels.
The figure tests check the figures of real runs (palpation, cutting, organ, a sweep) with it."""

import contextlib
import re
from pathlib import Path

import numpy as np


def _facts(fig) -> dict:
    from orchestrator.fields import tick_overlaps

    fig.canvas.draw()
    renderer = fig.canvas.get_renderer()
    width = fig.bbox.width
    titles = [fig._suptitle] if fig._suptitle is not None else []
    titles += [ax.title for ax in fig.axes if ax.get_title()]
    clipped = [t.get_text() for t in titles if t.get_window_extent(renderer).x0 < 0
               or t.get_window_extent(renderer).x1 > width]
    title = fig._suptitle.get_text() if fig._suptitle is not None else ""
    panels, bars, legends = [], [], []
    for ax in fig.axes:
        colorbar = getattr(ax, "_colorbar", None)
        if colorbar is not None:
            bars.append((float(colorbar.norm.vmin), float(colorbar.norm.vmax), colorbar.ax.get_ylabel()))
            continue
        title = title or ax.get_title()
        labels = [ax.get_xlabel(), ax.get_ylabel()] + ([ax.get_zlabel()] if hasattr(ax, "get_zlabel") else [])
        panels.append({"labels": labels, "shared_x": ax.get_xlabel() == "" and ax.get_shared_x_axes().get_siblings(ax) != [ax]})
        legend = ax.get_legend()
        if legend is not None and not hasattr(ax, "get_zlabel"):  # (a 3-D picture's sits in a corner)
            box = legend.get_window_extent(fig.canvas.get_renderer()).transformed(ax.transAxes.inverted())
            legends.append((box.x0, box.x1, box.y0, box.y1))
    return {"title": title, "panels": panels, "colour_bars": bars, "legends": legends,
            "overlaps": tick_overlaps(fig), "clipped_titles": clipped}


@contextlib.contextmanager
def recorded_figures():
    """Within it, every figure saved is also described: yields {file name: facts} (facts: title, clipped_titles
    (those wider than the figure), panels (their axis labels), colour_bars (vmin, vmax, label), legends (boxes in their axes' fraction),
    overlaps (tick labels), size (pixels, of the file written)); a 3-D panel's legend is not among them."""
    import matplotlib.figure
    from PIL import Image

    seen = {}
    save = matplotlib.figure.Figure.savefig

    def savefig(fig, path, *args, **kwargs):
        facts = _facts(fig)
        save(fig, path, *args, **kwargs)
        facts["size"] = Image.open(path).size
        seen[Path(path).name] = facts

    matplotlib.figure.Figure.savefig = savefig
    try:
        yield seen
    finally:
        matplotlib.figure.Figure.savefig = save


def assert_readable(name: str, facts: dict):
    """A figure a reader can trust on its face: a title that fits in it, every panel's axes labelled (a panel sharing the
    x axis of the one below may leave its own blank), no tick labels over each other, a legend outside
    its panel's data where it has one of several entries, at least 600 x 300 pixels."""
    assert facts["title"].strip(), f"{name}: no title"
    assert not facts["clipped_titles"], f"{name}: a title wider than the figure: {facts['clipped_titles']}"
    for panel in facts["panels"]:
        x, y, *z = panel["labels"]
        assert y.strip() and (x.strip() or panel["shared_x"]) and all(s.strip() for s in z), f"{name}: {panel}"
    assert facts["overlaps"] == [], f"{name}: tick labels overlap: {facts['overlaps']}"
    for x0, x1, y0, y1 in facts["legends"]:  # in its axes' fraction: outside [0, 1] x [0, 1]
        assert x0 >= 1.0 or x1 <= 0.0 or y0 >= 1.0 or y1 <= 0.0, f"{name}: a legend over the data"
    width, height = facts["size"]
    assert width >= 600 and height >= 300, f"{name}: {facts['size']}"


def largest_mm_in_title(title: str) -> float:
    """The largest |u| a deformed picture's title states ("|u| up to 3.1 mm"), mm."""
    found = re.search(r"\|u\| up to ([0-9.eE+-]+) mm", title)
    assert found, title
    return float(found.group(1))


def largest_drawn_mm(layers) -> float:
    """The largest |u| of the nodes of the cells drawn of the meshes given ((mesh, displacement, cells left
    out or None) each), mm: what a deformed picture's colour scale must reach (under a tool the largest
    displacement is on the surface, which is what is drawn)."""
    top = 0.0
    for mesh, u, hidden in layers:
        cells = np.concatenate([c.data for c in mesh.cells])
        if hidden is not None:
            cells = cells[~np.asarray(hidden, bool)]
        magnitude = np.linalg.norm(np.asarray(u, float).reshape(-1, 3)[: len(mesh.points)], axis=1)
        top = max(top, float(magnitude[np.unique(cells)].max(initial=0.0)) * 1e3)
    return top
