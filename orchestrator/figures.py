"""The run's figures, drawn from its files: signals.png and rates.png from signals.csv and timing.json,
deformed.png from the last field frames."""

import json
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from orchestrator.errors import ScenarioError
from orchestrator.recorders import read_signals

if TYPE_CHECKING:
    from orchestrator.recorders import FieldRecorder


def replot_run(folder: Path) -> list[Path]:
    """Every figure of the run in ``folder`` drawn again from its files (signals.png, rates.png,
    deformed.png). Raises ScenarioError when its signals.csv has no rows."""
    import tomllib

    from orchestrator.fields import last_frames

    written = plot_signals(folder)
    if not written:
        raise ScenarioError(f"{folder}: signals.csv has no rows to plot")
    units = {}
    if (folder / "run.toml").is_file():
        units = tomllib.loads((folder / "run.toml").read_text()).get("units", {})
    layers = {key: (mesh, u, t, units.get(key.split(".")[0], {}).get("parameters", {}).get("region_index"),
                    np.concatenate(mesh.cell_data["removed"]) if "removed" in mesh.cell_data else None)
              for key, (mesh, u, t) in last_frames(folder / "fields").items()}
    return written + draw_body(folder, layers)


def picture_of(folder: Path, fields: "FieldRecorder") -> list[Path]:
    """deformed.png: the body at the last frame the FieldRecorder kept (draw_body)."""
    layers = {k: (mesh, fields.last[k], fields.last_time[k], fields.regions[k], fields.last_cells[k].get("removed"))
              for k, mesh in fields.meshes.items() if mesh is not None and fields.last[k] is not None}
    return draw_body(folder, layers)


def draw_body(folder: Path, layers: dict) -> list[Path]:
    """deformed.png (and deformed.<unit>.png of a cut child no longer active) from ``layers``: field key -> (mesh, displacement, time of the frame, region_index,
    cells removed (one value per cell, nonzero: removed) or None).

    The parent is the field whose mesh marks its regions (cell data region_mask); a child field whose
    last frame is the newest (its unit was active at the end) is drawn in the place of its region, the
    parent's cells there left out. The region is outlined when the coarse unit's active_region is
    recorded, and the tool tip drawn when device.tool.position is."""
    from orchestrator.fields import deformed_picture, in_region

    if not layers:
        return []
    parents = [k for k, (mesh, *_) in layers.items() if "region_mask" in mesh.cell_data]
    parent = parents[0] if parents else next(iter(layers))
    newest = max(t for _, _, t, _, _ in layers.values())
    children = [k for k, (_, _, t, region, _) in layers.items() if k != parent and t == newest and region is not None]
    header, data = read_signals(Path(folder) / "signals.csv") if (Path(folder) / "signals.csv").is_file() else ([], [])
    last = dict(zip(header, data[-1])) if len(data) and data.size else {}
    tool = [last.get(f"device.tool.position[{i}]") for i in (1, 2, 3)]
    tool = None if None in tool else np.array(tool)
    mesh, u, _, _, removed = layers[parent]
    unit = parent.split(".")[0]
    masks = mesh.cell_data.get("region_mask")
    highlight, label, overlay, title = None, "", None, parent
    hidden = None if removed is None else np.asarray(removed) != 0
    if masks is not None and f"{unit}.active_region" in last:
        active = int(last[f"{unit}.active_region"])
        highlight, label = in_region(masks, active), f"active region {active}"
    if masks is not None and children:
        child = children[0]
        child_mesh, child_u, _, region, cut = layers[child]
        hidden = in_region(masks, int(region)) | (False if hidden is None else hidden)
        overlay = (child_mesh, child_u, None if cut is None else np.asarray(cut) != 0)
        title = f"{parent} with {child} (region {region}) in its place"
        if cut is not None and np.any(cut):
            title += f":\n{int(np.count_nonzero(cut))} elements cut away"
    pictures = [deformed_picture(mesh, u, Path(folder) / "deformed.png", tool, title=title, highlight=highlight,
                                 highlight_label=label, hidden=hidden, overlay=overlay,
                                 overlay_label=f"{children[0]}: fine mesh" if overlay else "")]
    # a child that was cut and is not active at the end: a picture of its own, its last frame
    for child, (child_mesh, child_u, t, region, cut) in layers.items():
        if child != parent and child not in children[:1] and cut is not None and np.any(cut):
            pictures.append(deformed_picture(
                child_mesh, child_u, Path(folder) / f"deformed.{child.split('.')[0]}.png", None,
                title=f"{child} at t = {t:g} s, when it was last active:\n{int(np.count_nonzero(cut))} elements cut away",
                hidden=np.asarray(cut) != 0))
    return pictures


COMPONENTS = ("x", "y", "z")


def _draw_lines(ax, t, data, cols, labels, kind):
    """One panel's lines: an Integer or a Boolean (``kind``, its FMI type; None: not known, so integral values
    count as one) as steps held between records, a Boolean with no and yes, an Integer with its values."""
    values = data[:, [k for k, _ in cols]]
    finite = values[np.isfinite(values)]
    discrete = kind in ("Integer", "Boolean") or (kind is None and finite.size > 0 and np.all(finite == np.round(finite)))
    for (k, _), label in zip(cols, labels):
        if discrete:  # held between records, as the unit gave it: steps, not slopes
            ax.step(t, data[:, k], where="post", lw=0.9, label=label)
        else:
            ax.plot(t, data[:, k], lw=0.9, label=label)
    if discrete:
        levels = np.unique(finite)
        if kind == "Boolean":
            ax.set_yticks([0, 1], ["no", "yes"])
            ax.set_ylim(-0.15, 1.15)
        elif levels.size <= 8:
            ax.set_yticks(levels, [f"{int(v)}" for v in levels])


def plot_signals(folder: Path) -> list[Path]:
    """signals.png: one panel per recorded signal, with its unit (signals.units.json) and a 3-vector's
    entries named x, y, z; a vector of more than 8 entries is drawn as an image over time, not as lines
    (its legend would overflow). rates.png from timing.json. Returns the files written."""
    import re

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    folder = Path(folder)
    path = folder / "signals.csv"
    if not path.is_file():
        return []
    header, data = read_signals(path)
    if data.size == 0 or len(header) < 2:
        return []
    units_file, types_file = folder / "signals.units.json", folder / "signals.types.json"
    units = json.loads(units_file.read_text()) if units_file.is_file() else {}
    types = json.loads(types_file.read_text()) if types_file.is_file() else {}  # (a run written before: none)
    groups = {}
    # a unit on the wall clock has its own time column (orchestrator.recorders.SignalRecorder): its values
    # are drawn against it, and the column itself is not a signal
    own_time = {h[: -len(".time")]: k for k, h in enumerate(header) if k and h.endswith(".time")}
    for k, h in enumerate(header[1:], start=1):
        if np.isfinite(data[:, k]).any() and k not in own_time.values():  # a text column has nothing to draw
            groups.setdefault(re.sub(r"\[[\d,]+\]$", "", h), []).append((k, h))
    if not groups:
        return []
    fig, axes = plt.subplots(len(groups), 1, figsize=(9, 1.9 * len(groups) + 0.6), sharex=True, squeeze=False)
    t = data[:, 0]
    for ax, (name, cols) in zip(axes[:, 0], groups.items()):
        unit = units.get(name)
        label = f"{name} ({unit})" if unit else name
        if len(cols) > 8:
            image = ax.imshow(data[:, [k for k, _ in cols]].T, aspect="auto", origin="lower", interpolation="nearest",
                              extent=(t[0], t[-1], 0.5, len(cols) + 0.5))
            fig.colorbar(image, ax=ax, pad=0.01, label=unit or "")
            ax.set_ylabel(f"{name}\nentry", fontsize=8)
            continue
        names = COMPONENTS if len(cols) == 3 else [h[len(name):] for _, h in cols]
        owner = name.split(".", 1)[0]
        x = data[:, own_time[owner]] if owner in own_time else t
        _draw_lines(ax, x, data, cols, [entry or name for entry in names], types.get(name))
        ax.set_ylabel(label, fontsize=8)
        if len(cols) > 1:  # beside the panel, not over its data
            ax.legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.005, 1.0), borderaxespad=0.0)
    axes[-1, 0].set_xlabel("time (s)")
    fig.suptitle(f"{folder.name}: recorded signals over {t[-1] - t[0]:g} s", fontsize=9)
    # fixed margins, in inches, instead of tight_layout (which took about 0.4 s of a 2.5 s demo run)
    height = fig.get_figheight()
    fig.subplots_adjust(left=0.1, right=0.92, top=1 - 0.45 / height, bottom=0.5 / height, hspace=0.3 / 1.9)
    out = folder / "signals.png"
    fig.savefig(out, dpi=110)
    plt.close(fig)
    written = [out]
    timing = folder / "timing.json"
    if timing.is_file():
        units = json.loads(timing.read_text())["units"]
        fig, ax = plt.subplots(figsize=(6, 3.4))
        names = list(units)
        x = np.arange(len(names))
        ax.bar(x - 0.2, [units[u]["nominal_rate_hz"] for u in names], 0.4, label="nominal")
        ax.bar(x + 0.2, [units[u]["achieved_rate_hz"] or 0 for u in names], 0.4,
               label="achieved while active (wall clock)")
        shares = [units[u].get("active_share") for u in names]  # (a run written before it has none)
        labels = [u if share is None else f"{u}\nactive {100 * share:.0f}%" for u, share in zip(names, shares)]
        ax.set_xticks(x, labels)
        ax.set_yscale("log")
        ax.set_ylabel("steps per second")
        ax.set_xlabel("unit, and its share of the stepping loop's wall time active", fontsize=8)
        fig.suptitle(f"{folder.name}: steps per second of each unit", fontsize=9)
        ax.legend(fontsize=8, loc="lower left", bbox_to_anchor=(0.0, 1.01), ncols=2, borderaxespad=0.0)  # above the bars
        fig.subplots_adjust(left=0.13, right=0.98, top=0.8, bottom=0.24)
        fig.savefig(folder / "rates.png", dpi=110)
        plt.close(fig)
        written.append(folder / "rates.png")
    return written
