"""Long run: the palpation scenario looped for 10^6 device steps through FMI; energy and memory stay flat.

Run:  .venv/bin/python tests/benchmarks/bench_longrun.py            (about 8 minutes)
Writes results/benchmarks/longrun.md. Not a test.

The operator repeats a 5 s cycle read from a CSV trajectory: press 5 mm at x = 3.5 cm (1 s), slide 3 cm
along x into the second region (2 s), lift (1 s), return lifted (1 s); 50 cycles at 4 kHz = 10^6 device
steps, two region switches per cycle. The resident set size of the process is sampled every 2 s.
"""

import argparse
import csv
import os
import sys
import tempfile
import threading
import time
from pathlib import Path

for _name in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):  # one core, as bench_realtime
    os.environ.setdefault(_name, "1")

import numpy as np  # noqa: E402

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT))

from tests.benchmarks.bench_fe import machine  # noqa: E402
from tests.benchmarks.bench_realtime import PALPATION, ensure_fmus, timed_ticks  # noqa: E402

CYCLE = 5.0
LONG_TICK = 3e-3  # s: ticks kept for the table (a fine tick at 4 kHz takes about 0.6 ms, a coarse one 1.5)


def rss_mb() -> float:
    for line in Path("/proc/self/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1]) / 1024
    return float("nan")


def write_trajectory(path: Path, cycles: int):
    """time, x, y, z of the looped palpation, 100 points per second (the device interpolates)."""
    x0, y0, z_up, depth, slide = 0.035, 0.04, 0.043, 0.005, 0.03
    rows = []
    for k in range(int(cycles * CYCLE * 100) + 1):
        t = k / 100
        s = t % CYCLE
        ease = lambda a: 0.5 * (1 - np.cos(np.pi * np.clip(a, 0.0, 1.0)))  # noqa: E731
        if s < 1.0:
            x, z = x0, z_up - depth * ease(s)
        elif s < 3.0:
            x, z = x0 + slide * ease((s - 1.0) / 2.0), z_up - depth
        elif s < 4.0:
            x, z = x0 + slide, z_up - depth * (1 - ease(s - 3.0))
        else:
            x, z = x0 + slide * (1 - ease(s - 4.0)), z_up
        rows.append((t, x, y0, z))
    with open(path, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["time", "x", "y", "z"])
        w.writerows(rows)


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--cycles", type=int, default=50)
    parser.add_argument("--out", type=Path, default=Path("results/benchmarks/longrun.md"))
    args = parser.parse_args()
    from orchestrator.run import run_system

    ensure_fmus()
    folder = Path(tempfile.mkdtemp(prefix="norton_long_"))
    trajectory = folder / "loop.csv"
    write_trajectory(trajectory, args.cycles)
    stop = args.cycles * CYCLE
    text = PALPATION.read_text().replace('"../../fmus/build/', f'"{ROOT / "fmus" / "build"}/')
    text = text.replace("stop_time = 3.0", f"stop_time = {stop}").replace("output_interval = 0.005",
                                                                          "output_interval = 0.01")
    text = text.replace("visual_interval = 0.05", "visual_interval = 1.0")
    text = text.replace('"operator.preset" = "press-and-slide", "operator.slide" = 0.03',
                        f'"operator.csv" = "{trajectory}"')
    path = folder / "longrun.toml"
    path.write_text(text)

    samples, done = [], threading.Event()

    def sample():
        t0 = time.perf_counter()
        while not done.is_set():
            samples.append((time.perf_counter() - t0, rss_mb()))
            done.wait(2.0)

    sampler = threading.Thread(target=sample, daemon=True)
    start_rss = rss_mb()
    sampler.start()
    with timed_ticks(longer_than=LONG_TICK) as ticks:
        out = run_system(path, out=folder / "run", progress=True)
    done.set()
    sampler.join()
    end_rss = rss_mb()

    with open(out / "signals.csv") as f:
        rows = list(csv.reader(f))
    header, data = rows[0], np.array(rows[1:], dtype=float)
    t, energy = data[:, 0], data[:, header.index("coarse.energy")]
    force = data[:, header.index("device.rendered_force[3]")]
    active = data[:, header.index("coarse.active_region")]
    switches = int(np.count_nonzero(np.diff(active)))
    # the longest tick around each switch (the signals are sampled: within two samples of the change)
    at = t[1:][np.diff(active) != 0]
    window = 2 * (t[1] - t[0])
    around = [max((dt for dt, when in ticks if abs(when - a) <= window), default=0.0) for a in at]
    others = [dt for dt, when in ticks if np.min(np.abs(at - when), initial=np.inf) > window]
    per_cycle = [(energy[(t >= k * CYCLE) & (t < (k + 1) * CYCLE)].max(),
                  force[(t >= k * CYCLE) & (t < (k + 1) * CYCLE)].max()) for k in range(args.cycles)]
    import json

    timing = json.loads((out / "timing.json").read_text())
    rss = np.array([r for _, r in samples])
    warm = rss[len(rss) // 10:] if len(rss) > 10 else rss
    lines = ["# Long run", "", f"Machine: {machine()}.",
             f"Command: `.venv/bin/python tests/benchmarks/bench_longrun.py --cycles {args.cycles}`.", "",
             f"{args.cycles} cycles of {CYCLE:g} s of looped palpation, device 4 kHz "
             f"({timing['units']['device']['steps']} device steps), {switches} region switches.", "",
             "| quantity | value |", "|---|---:|",
             f"| wall time | {timing['wall_seconds']:.0f} s (real-time factor {timing['real_time_factor']:.2f}) |",
             f"| resident set size at start (before the FMUs load) | {start_rss:.0f} MB |",
             f"| resident set size after 10% of the run / at the end of the run | {warm[0]:.0f} MB / {rss[-1]:.0f} MB |",
             f"| resident set size after the run (units freed) | {end_rss:.0f} MB |",
             f"| largest growth of the resident set after 10% of the run | {warm.max() - warm[0]:.1f} MB |",
             f"| peak coarse energy, first / last cycle | {per_cycle[0][0]:.3e} / {per_cycle[-1][0]:.3e} J |",
             f"| peak rendered force, first / last cycle | {per_cycle[0][1] * 1e3:.2f} / {per_cycle[-1][1] * 1e3:.2f} mN |",
             f"| largest peak coarse energy of any cycle / first cycle's | "
             f"{max(e for e, _ in per_cycle) / per_cycle[0][0]:.3f} |",
             f"| longest tick at the first switch (the new child factors its matrix) / at any later switch "
             f"(under {LONG_TICK * 1e3:g} ms: 0) | "
             f"{max(around[:1], default=0) * 1e3:.1f} / {max(around[1:], default=0) * 1e3:.1f} ms |",
             f"| longest tick away from the switches | "
             + (f"{max(others) * 1e3:.1f} ms ({len(others)} over {LONG_TICK * 1e3:g} ms) |" if others
                else f"under {LONG_TICK * 1e3:g} ms |")]
    report = "\n".join(lines) + "\n"
    print(report)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(report)


if __name__ == "__main__":
    main()
