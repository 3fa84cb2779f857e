"""How long a region switch holds the master up: the tick at the switch against the other coarse ticks.

Run:  .venv/bin/python tests/benchmarks/bench_switch.py [--bodies paper large organ] [--repeats 2]
      [--out results/benchmarks/switch.md]

Deterministic sequential runs of models/systems/palpation.toml (the paper's body) and of
models/systems/large.toml (36k parent DOFs) and models/systems/organ.toml (each region's matrices built
at its first switch: the pause a new region costs), on FMUs built into a temporary folder, BLAS on one thread,
each tick of the master timed (tick_timer.TickTimer). The switch is the coarse tick at which
coarse.active_region changes (signals.csv); the table gives its length, the median of the other coarse
ticks (the coarse step and the faster units' step that ends there) and the median tick. In a real-time
run the device's loop runs on meanwhile on the last tool-port equivalent it has: this is how long its
data stop coming. Not a test: the figures depend on the machine and its load.
"""

import argparse
import os
import platform
import subprocess
import sys
import tempfile
from datetime import datetime, timezone
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT))
from tests.benchmarks.large_build import large_description  # noqa: E402 (after the path)
os.environ.update(OPENBLAS_NUM_THREADS="1", OMP_NUM_THREADS="1", MKL_NUM_THREADS="1")
CLI = str(Path(sys.executable).parent / "norton-cosim")
SYSTEMS = {"paper": ROOT / "models" / "systems" / "palpation.toml", "large": ROOT / "models" / "systems" / "large.toml",
           "organ": ROOT / "models" / "systems" / "organ.toml"}


def organ_description(folder: Path) -> str:
    """models/bodies/organ.toml's FMUs built into ``folder``/organ; models/systems/organ.toml on them."""
    out = Path(folder) / "organ"
    subprocess.run([CLI, "build", "--config", str(ROOT / "models" / "bodies" / "organ.toml"), "--out", str(out),
                    "--no-validate"], check=True, capture_output=True)
    return SYSTEMS["organ"].read_text().replace("../../fmus/build/organ/", f"{out}/")


def measure(system: Path, out: Path) -> dict:
    from orchestrator import master
    from orchestrator.recorders import read_signals
    from orchestrator.run import run_system
    from tests.benchmarks.tick_timer import timed_masters

    with timed_masters(master.Master) as ticks:
        folder = run_system(system, out=out, progress=False)
    header, data = read_signals(folder / "signals.csv")
    region = data[:, header.index("coarse.active_region")]
    switches = data[1:, 0][np.diff(region) != 0]
    seconds, ends = (np.array(x) for x in zip(*ticks[1:]))  # (the first: from set-up to the first tick)
    from orchestrator.description import load_description

    desc = load_description(system)
    coarse_step = desc.units["coarse"].step
    coarse = np.flatnonzero(np.isclose(np.mod(ends + 1e-9, coarse_step), 0.0, atol=1e-6))  # the coarse ticks
    # the region a row shows changed at the last coarse tick ending at or before that row's time
    switch_ticks = [int(coarse[ends[coarse] <= s + 1e-9][-1]) for s in switches]
    others = np.setdiff1d(coarse, switch_ticks)
    return {"switches": [(float(ends[i]), float(seconds[i])) for i in switch_ticks],
            "coarse": float(np.median(seconds[others])), "tick": float(np.median(seconds))}


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--bodies", nargs="+", default=["paper", "large", "organ"], choices=sorted(SYSTEMS))
    parser.add_argument("--repeats", type=int, default=2)
    parser.add_argument("--out", type=Path, default=ROOT / "results" / "benchmarks" / "switch.md")
    args = parser.parse_args()
    started = datetime.now(timezone.utc)
    subprocess.run([CLI, "build", "--no-validate"], check=True, capture_output=True)
    rows = []
    with tempfile.TemporaryDirectory() as folder:
        folder = Path(folder)
        for body in args.bodies:
            system = SYSTEMS[body]
            if body in ("large", "organ"):
                system = folder / f"{body}.toml"
                system.write_text((large_description if body == "large" else organ_description)(folder))
            for r in range(args.repeats):
                m = measure(system, folder / f"{body}{r}")
                switches = ", ".join((f"{s:.2f} s" if s >= 1 else f"{1e3 * s:.1f} ms") + f" at {t:.2f} s"
                                     for t, s in m["switches"]) or "none"
                rows.append(f"| {body} | {r + 1} | {switches} | {1e3 * m['coarse']:.1f} | {1e3 * m['tick']:.3f} |")
                print(rows[-1], flush=True)
    lines = ["# How long a region switch holds the master up", "",
             f"Measured {started:%Y-%m-%d %H:%M} UTC on {platform.node()} ({os.cpu_count()} cores, Python "
             f"{platform.python_version()}), BLAS on one thread, by `.venv/bin/python tests/benchmarks/bench_switch.py "
             f"--bodies {' '.join(args.bodies)} --repeats {args.repeats}`: deterministic sequential runs of the "
             "description's 3 s (press, then slide across its regions; the organ's each built at its first switch), "
             "each tick of the master timed. The machine is shared; compare within this "
             "file only.", "",
             "| body | run | the switch's tick | other coarse ticks, median, ms | every tick, median, ms |",
             "|---|---|---|---|---|", *rows, "",
             "A coarse tick is the coarse step and the faster units' step that ends with it. In a real-time run the "
             "device's loop (its own process) steps on meanwhile, on the old child's last equivalent.", ""]
    args.out.write_text("\n".join(lines))
    print(args.out.read_text())


if __name__ == "__main__":
    main()
