"""Parameter sweeps: every combination of a grid, one run folder each, a summary table and figure.

    norton-cosim sweep models/systems/palpation.toml --grid 'coarse.E,fine0.E,fine1.E=3e3,5e3,8e3'

A grid entry ``names=values`` gives one list of values to one or more ``unit.parameter`` names at once
(all get the same value: a material shared by several units); several entries multiply. Each run is
its own process (pythonfmu FMUs share their host's interpreter, so runs must not share one): local
processes by default, or the workers of a Dask distributed cluster given its scheduler address. A run
that fails is a row with its message; the others go on.
"""

import csv
import itertools
import json
import math
import time
import tomllib
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass
from datetime import datetime
from pathlib import Path

from orchestrator.errors import CosimError, ScenarioError


@dataclass(frozen=True)
class Axis:
    names: tuple  # ("coarse.E", "fine0.E")
    values: tuple


def parse_grid(entries) -> list[Axis]:
    axes, problems = [], []
    for text in entries:
        names, sep, values = str(text).partition("=")
        names = tuple(n.strip() for n in names.split(",") if n.strip())
        bad = [n for n in names if "." not in n]
        try:
            parsed = tuple(_value(v) for v in values.split(",") if v.strip())
        except ValueError as exc:
            problems.append(f"--grid {text!r}: {exc}")
            continue
        if not sep or not names or bad or not parsed:
            problems.append(f"--grid {text!r}: expected 'unit.parameter[,unit.parameter...]=value,value,...'")
            continue
        axes.append(Axis(names, parsed))
    if not axes and not problems:
        problems.append("a sweep needs at least one --grid")
    if problems:
        raise ScenarioError(problems)
    return axes


def _value(text: str):
    text = text.strip()
    for kind in (int, float):
        try:
            value = kind(text)
        except ValueError:
            continue
        if isinstance(value, float) and not math.isfinite(value):
            raise ValueError(f"{text!r} is not a finite number")
        return value
    if text in ("true", "false"):
        return text == "true"
    return text


def combinations(axes) -> list[dict]:
    """Every point of the grid: {"unit.parameter": value}."""
    out = []
    for values in itertools.product(*(a.values for a in axes)):
        point = {}
        for axis, v in zip(axes, values):
            point.update({n: v for n in axis.names})
        out.append(point)
    return out


def variant_texts(path: Path, points: list) -> tuple[list, object]:
    """(the description at ``path`` as it runs, once per point with the point's parameters set: ``body.<name>``
    in its [body] table (every unit that has the parameter), ``<unit>.<name>`` among the unit's own; the
    base's resolved system). The base is checked against its FMUs and resolved once
    (orchestrator.writing.resolved_description: FMU and file paths absolute)."""
    import copy

    import tomli_w

    from orchestrator.opening import check_system
    from orchestrator.writing import resolved_description

    desc, system = check_system(path)  # checks the base description against its FMUs, reports its problems
    unknown = sorted({n.split(".", 1)[0] for point in points for n in point} - set(desc.units) - {"body"})
    if unknown:
        raise ScenarioError(f"{path}: the grid names unknown units: {', '.join(unknown)}")
    base = resolved_description(desc, system, desc.stop_time, desc.real_time)
    texts = []
    for point in points:
        data = copy.deepcopy(base)
        for name, value in point.items():
            unit, parameter = name.split(".", 1)
            if unit == "body":
                data.setdefault("body", {})[parameter] = value
            else:
                data["units"][unit].setdefault("parameters", {})[parameter] = value
        texts.append(tomli_w.dumps(data))
    return texts, system


def run_one(description: str, folder: str) -> dict:
    """Run one variant in this process; never raises: the row says what happened."""
    from orchestrator.run import run_system

    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / "description.toml"
    path.write_text(description)
    t0 = time.perf_counter()
    try:
        out = run_system(path, out=folder / "run", progress=False)
    except CosimError as exc:
        return {"status": f"failed: {str(exc).splitlines()[0]}", "wall_seconds": time.perf_counter() - t0}
    except Exception as exc:  # a sweep reports every run, whatever went wrong in one
        return {"status": f"failed: {type(exc).__name__}: {exc}", "wall_seconds": time.perf_counter() - t0}
    return {"status": "ok", "wall_seconds": time.perf_counter() - t0, **signal_summary(out / "signals.csv")}


def signal_summary(path: Path) -> dict:
    """Per recorded signal: its largest magnitude with its sign ("peak:<name>": -0.05 for a force that
    pressed down), how far it went ("range:<name>", max - min: a position's peak would be its start)
    and its last value ("final:<name>")."""
    import numpy as np

    from orchestrator.recorders import read_signals

    header, data = read_signals(path)
    out = {}
    for k, name in enumerate(header[1:], start=1):
        if name.endswith(".time") and name.count(".") == 1:  # a unit's own time (on the wall clock): not a signal
            continue
        column = data[:, k][np.isfinite(data[:, k])] if data.size else []
        if len(column):
            out[f"peak:{name}"] = float(column[np.argmax(np.abs(column))])
            out[f"range:{name}"] = float(column.max() - column.min())
            out[f"final:{name}"] = float(column[-1])
    return out


def sweep(path, grid, results=Path("results"), out=None, workers=None, scheduler=None, metric=None,
          progress=print) -> Path:
    """Run every combination of ``grid`` (entries as for --grid); returns the sweep folder."""
    path = Path(path)
    axes = parse_grid(grid)
    points = combinations(axes)
    texts, system = variant_texts(path, points)
    name = tomllib.loads(path.read_text()).get("name", path.stem)
    folder = Path(out) if out else Path(results) / f"{name}-sweep-{datetime.now().strftime('%Y%m%d-%H%M%S')}"
    if folder.exists() and any(folder.iterdir()):
        raise ScenarioError(f"{folder}: exists and is not empty; a sweep never overwrites another")
    folder.mkdir(parents=True, exist_ok=True)
    run_dirs = [str(folder / f"run_{i:03d}") for i in range(len(points))]
    progress(f"{len(points)} runs into {folder} ({'dask at ' + scheduler if scheduler else 'local processes'})")
    if scheduler:
        from dask.distributed import Client

        with Client(scheduler) as client:
            futures = client.map(run_one, texts, run_dirs, pure=False)
            rows = client.gather(futures)
    else:
        with ProcessPoolExecutor(max_workers=workers) as pool:
            rows = list(pool.map(run_one, texts, run_dirs))
    table = write_summary(folder, points, run_dirs, rows)
    units = quantity_units(system, axes, run_dirs)
    (folder / "sweep.json").write_text(json.dumps({"grid": [[list(a.names), list(a.values)] for a in axes],
                                                   "metric": metric, "units": units}, indent=1))
    figure = plot_summary(folder, axes, points, rows, metric, units)
    failed = sum(r["status"] != "ok" for r in rows)
    progress(f"done: {len(rows) - failed} ok, {failed} failed; summary in {table}")
    if figure is None and len(rows) > failed:
        progress("no summary.png: no recorded signal's peak or range changed across the runs by more than "
                 "round-off (give one with --metric)")
    return folder


def quantity_units(system, axes, run_dirs) -> dict:
    """The units of the swept parameters (from the FMUs' model descriptions, as ``system`` resolved them;
    ``body.<name>``: the first unit that has it) and of the recorded signals (a run's signals.units.json),
    by name; what has none is left out."""
    units, variables = {}, system.variables
    for name in (n for a in axes for n in a.names):
        unit, _, parameter = name.partition(".")
        found = [vs[parameter] for u, vs in variables.items() if parameter in vs and unit in (u, "body")]
        if found and found[0].unit:
            units[name] = found[0].unit
    for run in run_dirs:
        given = Path(run) / "run" / "signals.units.json"
        if given.is_file():
            units.update(json.loads(given.read_text()))
            break
    return units


def write_summary(folder: Path, points, run_dirs, rows) -> Path:
    parameters = list(points[0])
    metrics = sorted({k for r in rows for k in r if k not in ("status", "wall_seconds")})
    path = folder / "summary.csv"
    with open(path, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["run"] + parameters + ["status", "wall_seconds"] + metrics)
        for run, point, row in zip(run_dirs, points, rows):
            w.writerow([Path(run).name] + [point[p] for p in parameters] + [row["status"], f"{row['wall_seconds']:.3f}"]
                       + [row.get(m, "") for m in metrics])
    return path


def replot_summary(folder: Path):
    """summary.png drawn again from a sweep folder's summary.csv (and sweep.json, which keeps the grid's
    axes: names that shared one --grid; without it each parameter column is an axis of its own)."""
    with open(Path(folder) / "summary.csv", newline="") as f:
        table = list(csv.DictReader(f))
    if not table:
        return None
    columns = list(table[0])
    parameters = columns[1: columns.index("status")]
    settings = json.loads((Path(folder) / "sweep.json").read_text()) if (Path(folder) / "sweep.json").is_file() else {}
    axes = [Axis(tuple(n), tuple(v)) for n, v in settings.get("grid", [])] or [
        Axis((p,), tuple(dict.fromkeys(_value(r[p]) for r in table))) for p in parameters]
    points = [{p: _value(r[p]) for p in parameters} for r in table]
    rows = [{k: (float(v) if k not in ("run", "status") and v != "" else v) for k, v in r.items()
             if k not in parameters and v != ""} for r in table]
    return plot_summary(Path(folder), axes, points, rows, settings.get("metric"), settings.get("units"))


# a signal this far below the largest of its quantity's components (or a scalar's own spread this far below
# its size) is round-off, not something the grid moved: the y-component of a press's resultant force is
# about 1e-16 N beside 0.05 N in z, and its spread relative to itself is as large as any
ROUND_OFF = 1e-9
SUMMARY_KINDS = ("peak:", "range:")


def most_varied(rows) -> str | None:
    """The peak or range metric that changes most across the runs relative to its size, among those above
    round-off (ROUND_OFF): what the grid moved."""
    names = sorted({k for r in rows for k in r if k.startswith(SUMMARY_KINDS)})
    size = {k: max((abs(r[k]) for r in rows if k in r), default=0.0) for k in names}
    quantity = {k: k.split(":", 1)[1].split("[", 1)[0] for k in names}  # the signal without its component
    largest = {}
    for k in names:
        largest[quantity[k]] = max(largest.get(quantity[k], 0.0), size[k])
    best, spread = None, 0.0
    for k in names:
        values = [r[k] for r in rows if k in r]
        if size[k] <= ROUND_OFF * largest[quantity[k]] or size[k] == 0.0:
            continue
        relative = (max(values) - min(values)) / size[k]
        if relative > max(spread, ROUND_OFF):
            best, spread = k, relative
    return best


def summary_labels(axes, metric: str, units: dict) -> tuple[str, str]:
    """(x label, y label) of summary.png: the first grid axis's parameters and the metric, with their
    units where the FMUs declare them (``units``: a parameter's or a recorded signal's name -> unit)."""
    def unit_of(name):
        base = name.split("[", 1)[0]
        return units.get(name) or units.get(base)

    x_unit = unit_of(axes[0].names[0])
    kind, _, signal = metric.partition(":")
    y_unit = unit_of(signal)
    words = {"peak": "peak (largest magnitude, signed)", "range": "range (max - min)", "final": "final value"}
    x = ", ".join(axes[0].names) + (f" ({x_unit})" if x_unit else "")
    y = f"{signal}: {words.get(kind, kind)}" + (f" ({y_unit})" if y_unit else "")
    return x, y


def plot_summary(folder: Path, axes, points, rows, metric=None, units=None):
    """summary.png: ``metric`` (default: the peak or range that varies most, ``most_varied``) against the
    first grid axis, one line per combination of the other axes; labels with ``units`` (summary_labels)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    ok = [(p, r) for p, r in zip(points, rows) if r["status"] == "ok"]
    metric = metric or most_varied([r for _, r in ok])
    if not ok or metric is None:
        return None
    x_name = axes[0].names[0]
    lines = {}
    for p, r in ok:
        key = tuple((a.names[0], p[a.names[0]]) for a in axes[1:])
        lines.setdefault(key, []).append((p[x_name], r.get(metric, math.nan)))
    fig, ax = plt.subplots(figsize=(8, 4) if len(axes) > 1 else (6, 4))
    for key, xy in lines.items():
        xy.sort()
        ax.plot([a for a, _ in xy], [b for _, b in xy], "o-", label=", ".join(f"{n} = {v}" for n, v in key) or None)
    xlabel, ylabel = summary_labels(axes, metric, units or {})
    ax.set(xlabel=xlabel, ylabel=ylabel, title=f"sweep over {', '.join(a.names[0] for a in axes)}")
    if len(axes) > 1:  # beside the panel, not over its lines
        ax.legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.02, 1.0), borderaxespad=0.0)
    fig.tight_layout()
    out = folder / "summary.png"
    fig.savefig(out, dpi=110)
    plt.close(fig)
    return out
