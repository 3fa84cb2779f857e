"""The Norton coupling at large rate ratios (issue 21): where it stands, per m, material, body and scheme.

Run:  .venv/bin/python tests/benchmarks/bench_large_m.py [--out results/benchmarks/coupling_large_m.md]

Measured as tests/large_m.py does (its docstring has the bodies and loads), for the region port's
scheme (mean force, the parent's static spring beside the damper, the rest of the equivalent force on
the line of its trend: "spring") and, beside it, the schemes it replaced: the same with the rest flat
("flat", the spring as it came first), the mean force with the damper alone ("mean", until the spring)
and the end force ("end") (docs/design.md, "The Norton port", "The port's spring", "The rest's trend"):

- undamped, a 50 mN half-sine pulse over 5 intervals, at least 10^4 child steps: the largest and the last
  energy after the pulse over the energy at its end, and the decay rate (the scheme's numerical
  dissipation: what a user feels as damping);
- damped, a 2 mm smooth indentation at 2 Hz for 1 s: the RMS force error against the monolithic body
  stepped at h, beside the monolithic body stepped at H (the bar), and the wall time per coarse
  interval (a parent step and m child steps, Python driver, BLAS on one thread).
"""

import argparse
import os
import platform
import sys
import time
from datetime import datetime, timezone
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT))

from threadpoolctl import threadpool_limits  # noqa: E402

from tests.large_m import MATERIALS, MS, body, energy_run, force_errors  # noqa: E402

# label: (scheme, spring, the rest's trend)
SCHEMES = {"spring": ("mean", True, True), "flat": ("mean", True, False), "mean": ("mean", False, False),
           "end": ("end", False, False)}
CASES = [("paper", label, m) for label in SCHEMES for m in MS] + [
    ("medium", label, m) for label in SCHEMES for m in (20, 50, 100)]


def row(name, label, E, m):
    scheme, spring, trend = SCHEMES[label]
    energy = energy_run(name, E, m, scheme=scheme, spring=spring, trend=trend)
    force_errors.cache_clear()  # timed: not from the cache
    error, bar, per = force_errors(name, E, m, scheme=scheme, clock=time.perf_counter, spring=spring, trend=trend)
    return dict(name=name, dofs=body(name, E, False).layers.parent.n_dofs, scheme=label, E=E, m=m,
                largest=energy.largest, last=energy.last, decay=energy.decay, error=error, bar=bar, per=per)


def table(rows) -> list[str]:
    lines = ["| parent DOFs | scheme | E (kPa) | m | energy, largest | energy, last | decay (1/s) | error | bar | "
             "error / bar | ms per interval |", "|---:|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|"]
    for r in rows:
        ratio = f"{r['error'] / r['bar']:.2f}" if r["bar"] > 0 else "-"
        lines.append(f"| {r['dofs']:,} | {r['scheme']} | {r['E'] / 1e3:g} | {r['m']} | {r['largest']:.3f} | "
                     f"{r['last']:.3f} | {r['decay']:.2f} | {r['error']:.2e} | {r['bar']:.2e} | {ratio} | "
                     f"{r['per'] * 1e3:.1f} |")
    return lines


def figure(rows, path: Path):
    """Energy rise and error over the bar against m, per scheme and material (the paper's parent: lines;
    the larger parent: open markers)."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (left, right) = plt.subplots(1, 2, figsize=(10, 4), constrained_layout=True)
    colours = {"spring": "tab:green", "flat": "tab:olive", "mean": "tab:blue", "end": "tab:red"}
    names = {"spring": "mean force + spring + trend", "flat": "mean force + spring, rest flat",
             "mean": "mean force, damper alone", "end": "end force"}
    for scheme in SCHEMES:
        for E, style in zip(MATERIALS, ("-", "--")):
            paper = [r for r in rows if r["name"] == "paper" and r["scheme"] == scheme and r["E"] == E]
            label = f"{names[scheme]}, E = {E / 1e3:g} kPa"
            left.plot([r["m"] for r in paper], [r["largest"] for r in paper], style, marker="o",
                      color=colours[scheme], label=label)
            ratios = [(r["m"], r["error"] / r["bar"]) for r in paper if r["bar"] > 0]
            right.plot(*zip(*ratios), style, marker="o", color=colours[scheme], label=label)
            medium = [r for r in rows if r["name"] == "medium" and r["scheme"] == scheme and r["E"] == E]
            left.plot([r["m"] for r in medium], [r["largest"] for r in medium], "s", mfc="none",
                      color=colours[scheme])
            right.plot([r["m"] for r in medium], [r["error"] / r["bar"] for r in medium], "s", mfc="none",
                       color=colours[scheme])
    left.axhline(1.02, color="k", lw=0.8)
    left.set(xscale="log", xlabel="m (parent step / child step)", ylabel="largest energy after the pulse / at its end",
             title="undamped: energy after a pulse (issue 21: at most 1.02)")
    right.axhline(1.0, color="k", lw=0.8)
    right.set(xscale="log", yscale="log", xlabel="m", ylabel="force error / monolithic body's at H",
              title="damped indentation: error over the bar (issue 21: at most 1)")
    left.legend(fontsize=8)
    fig.text(0.5, -0.02, "circles: the paper's parent (891 DOFs); squares: models/bodies/medium.toml (5,343 DOFs)",
             ha="center", fontsize=8)
    fig.savefig(path, dpi=90, bbox_inches="tight")
    plt.close(fig)


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=ROOT / "results" / "benchmarks" / "coupling_large_m.md")
    args = parser.parse_args()
    started = datetime.now(timezone.utc)
    rows = []
    with threadpool_limits(1):
        for name, scheme, m in CASES:
            for E in MATERIALS:
                rows.append(row(name, scheme, E, m))
                r = rows[-1]
                print(f"{name} {scheme} E {E:g} m {m}: energy {r['largest']:.3f} / {r['last']:.3f}, decay "
                      f"{r['decay']:.2f}/s, error {r['error']:.2e} (bar {r['bar']:.2e}), {r['per'] * 1e3:.1f} ms",
                      file=sys.stderr)
    lines = ["# The Norton coupling at large rate ratios", "",
             f"{started:%Y-%m-%d %H:%M} UTC, {platform.node()} ({os.cpu_count()} cores, Python "
             f"{platform.python_version()}, BLAS on one thread); `.venv/bin/python tests/benchmarks/bench_large_m.py`.",
             "Child step 1 ms, parent step m ms, 135 port DOFs; parents: the paper's (891 DOFs) and "
             "models/bodies/medium.toml (5,343 DOFs). Schemes: spring (the region port's: mean force, the parent's "
             "static spring beside the damper, the rest of the equivalent force on the line of its trend), flat "
             "(the same with the rest flat: the spring as it came first), mean (the damper alone, until the "
             "spring) and end (before that); docs/design.md \"The Norton port\", \"The port's spring\" and "
             "\"The rest's trend\".", "",
             "Energy: undamped, 50 mN half-sine over 5 intervals, at least 10^4 child steps; the largest and last "
             "energy after the pulse over the energy at its end, and the decay rate (numerical dissipation). "
             "Error: damped, 2 mm indentation at 2 Hz for 1 s, RMS force error against the monolithic body at "
             "1 ms; the bar is the monolithic body stepped at m ms. Issue 21 asks: energy never above 1.02, "
             "error no larger than the bar. Times: the Python driver, this machine, one sitting.", ""]
    picture = ROOT / "docs" / "coupling_large_m.png"  # a figure the docs show (results/ keeps tables only)
    figure(rows, picture)
    lines += ["![Energy and error against m](../../docs/coupling_large_m.png)", ""] + table(rows)
    args.out.write_text("\n".join(lines) + "\n")
    print("\n".join(lines))


if __name__ == "__main__":
    main()
