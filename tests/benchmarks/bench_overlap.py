"""The large body with its coarse mesh overlapped (``overlap = true``) against the same run without, in one
sitting: what the stepping loop costs, how long the master waits for the coarse mesh, and in real time how
late the device's steps and how old its data are.

Run:  .venv/bin/python tests/benchmarks/bench_overlap.py [--seconds 20] [--rounds 2]
      [--out results/benchmarks/overlap.md]
      .venv/bin/python tests/benchmarks/bench_overlap.py --coarse-steps [--steps 6]
      (prints what one coarse step of the large body costs, plain and with the pipelining data)

models/systems/large.toml on FMUs built from models/bodies/large.toml (36k parent DOFs, coarse at 10 Hz,
children at 1 kHz, device at 4 kHz), BLAS on one thread, each run a fresh `norton-cosim run` process.
Deterministic (not paced) and haptic loop (--haptic-loop), each with and without overlap, alternated
(A B A B ...) over ``--rounds`` so that the machine's drift falls on both alike. The rendered force is
compared with the first deterministic run without overlap. Not a test: the figures depend on the machine
and its load.
"""

import argparse
import os
import platform
import sys
import tempfile
from datetime import datetime, timezone
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))
from tests.benchmarks.bench_latency import ROOT, ms, run  # noqa: E402
from tests.benchmarks.large_build import LARGE_CONFIG, large_description  # noqa: E402

MODES = {"deterministic": [], "haptic loop": ["--haptic-loop"]}


def coarse_steps(steps: int):
    """The large body's CoarseUnit in this process: set-up, then ``steps`` plain steps, then as many with
    the pipelining data published before each (the first forms B1 and D), each timed."""
    import time
    import tomllib

    from threadpoolctl import threadpool_limits

    from fmus.facade import FMU_FACTORIZATION
    from models.bodyconfig import BodyConfig
    from models.fe import Material, RayleighDamping
    from models.units.coarse import CoarseUnit

    config = BodyConfig.from_dict(tomllib.loads(LARGE_CONFIG.read_text()))
    with threadpool_limits(limits=1):
        t = time.perf_counter()
        layers = config.layers()
        width = config.port_width(layers)
        unit = CoarseUnit(layers, Material(5e3, 0.45, 1000.0), RayleighDamping(2.0, 1e-3), 0.1, width,
                          method=FMU_FACTORIZATION, outside="auto").prepare()
        unit.start(0.0)
        print(f"{datetime.now(timezone.utc):%Y-%m-%d %H:%M} UTC, {platform.node()}: set-up "
              f"{time.perf_counter() - t:.1f} s, port width {width}")
        force = np.zeros(width)
        for pipelined in (False, True):
            step_ms, data_ms = [], []
            for _ in range(steps):
                if pipelined:
                    t = time.perf_counter()
                    unit.pipeline_data()
                    data_ms.append(1e3 * (time.perf_counter() - t))
                t = time.perf_counter()
                unit.step(force)
                step_ms.append(1e3 * (time.perf_counter() - t))
            print(("with pipelining" if pipelined else "plain") + ": step ms " + " ".join(f"{x:.0f}" for x in step_ms)
                  + ("; pipeline_data ms " + " ".join(f"{x:.0f}" for x in data_ms) if pipelined else ""))


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=20.0)
    parser.add_argument("--rounds", type=int, default=2)
    parser.add_argument("--out", type=Path, default=ROOT / "results" / "benchmarks" / "overlap.md")
    parser.add_argument("--coarse-steps", action="store_true", help="time the large body's coarse steps alone")
    parser.add_argument("--steps", type=int, default=6)
    args = parser.parse_args()
    if args.coarse_steps:
        coarse_steps(args.steps)
        return
    started = datetime.now(timezone.utc)
    rows = []
    with tempfile.TemporaryDirectory() as folder:
        folder = Path(folder)
        text = large_description(folder)
        plain, overlapped = folder / "plain.toml", folder / "overlapped.toml"
        plain.write_text(text)
        overlapped.write_text(text.replace("step = 0.1\n", "step = 0.1\noverlap = true\n", 1))
        reference = None
        for k in range(args.rounds):
            for mode, extra in MODES.items():
                for name, path in (("no", plain), ("yes", overlapped)):
                    r = run(path, folder / f"run{len(rows)}", extra, args.seconds)
                    if reference is None:
                        reference = r["force"]
                    rows.append(row(k + 1, mode, name, r, reference))
                    print(rows[-1], flush=True)
    write(args.out, rows, args.seconds, args.rounds, started)
    print(args.out.read_text())


def row(round_, mode: str, overlap: str, r: dict, reference) -> str:
    t = r["timing"]
    coarse = t["units"]["coarse"]
    loop = t.get("real_time", {}).get("on_the_clock", {}).get("device")
    late = " / ".join(ms(loop["lateness"], k) for k in ("p50", "p99.9", "max")) if loop else "-"
    age = " / ".join(ms(loop["input_age"], k) for k in ("p50", "max")) if loop else "0 (waits)"
    f = r["force"]
    diff = (np.sqrt(np.mean((f - reference) ** 2)) / np.sqrt(np.mean(reference ** 2))
            if f.shape == reference.shape else float("nan"))
    steps = f"{coarse.get('overlapped_steps', 0)} of {coarse['steps']}"
    return (f"| {round_} | {mode} | {overlap} | {t['loop_seconds']:.2f} | {coarse['step_seconds']:.2f} | {steps} | "
            f"{late} | {age} | {100 * diff:.3f}% | {t['cpu_seconds']:.1f} | "
            f"{t['setup_seconds']:.1f} |")


def write(path: Path, rows: list, seconds: float, rounds: int, started):
    lines = [
        "# The large body's coarse mesh overlapped with its children, or not",
        "",
        f"Measured {started:%Y-%m-%d %H:%M} UTC on {platform.node()} ({os.cpu_count()} cores, Python "
        f"{platform.python_version()}), BLAS on one thread, by `.venv/bin/python tests/benchmarks/bench_overlap.py "
        f"--seconds {seconds:g} --rounds {rounds}`: {seconds:g} s of models/systems/large.toml (36k parent DOFs, "
        "coarse 10 Hz, children 1 kHz, device 4 kHz), each run a fresh process, the runs alternated. The machine is "
        "shared; compare within a round.",
        "",
        "| round | mode | overlap | loop, s | master in coarse steps, s | coarse steps overlapped | device lateness "
        "p50 / p99.9 / max, ms | tool data age p50 / max, ms | force RMS diff | master CPU, s | set-up, s |",
        "|---|---|---|---|---|---|---|---|---|---|---|",
        *rows,
        "",
        "Loop: wall time of the stepping loop. Master in coarse steps: the master's wall time inside the coarse "
        "mesh's steps (overlapped: starting them and waiting for them). Force RMS diff: device.rendered_force[3] "
        "against the first deterministic run without overlap, every 5 ms. Master CPU: the master process's, set-up "
        "included (overlapped, the coarse mesh's set-up and steps are its worker's, not counted).",
        "",
    ]
    path.write_text("\n".join(lines))


if __name__ == "__main__":
    main()
