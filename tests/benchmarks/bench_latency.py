"""Real time on the paper's body and the large one: how late the device's steps are, how old its data,
and what it renders.

Run:  .venv/bin/python tests/benchmarks/bench_latency.py [--seconds 60] [--bodies paper large]
      [--out results/benchmarks/latency.md]

In one sitting, BLAS on one thread, each a fresh `norton-cosim run` process on models/systems/palpation.toml
(press and slide across two regions, the slide repeated to fill the run: the reference is the preset's
3 s, so longer runs hold the end position):
- deterministic: sequential, not paced (the reference for the rendered force);
- sequential real time (--real-time): every unit in one process, the master sleeping to the clock;
- haptic loop (--haptic-loop): the device in its worker on the clock, the rest in the master's process;
- concurrent real time (--concurrent --real-time): every unit in a worker, the device on the clock.
The large body (models/systems/large.toml on FMUs built from models/bodies/large.toml, 36k parent DOFs,
coarse at 10 Hz) runs the deterministic, sequential real-time and haptic-loop modes.
Per run: device-step lateness p50 / p99 / p99.9 / max (sequential: the master's lag at each tick; on
the clock: the loop's own), the age of the device's newest tool data and how late it arrived, the
master's deadline misses per unit, the rendered force against the deterministic run (RMS of the
difference over RMS of the force), CPU time of the master and of the device's loop, set-up time; the
worst lateness and data age at the region switch; the share of the CPU time the hypervisor stole.
Not a test: the figures depend on the machine and its load.
"""

import argparse
import json
import math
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

CLI = str(Path(sys.executable).parent / "norton-cosim")
SYSTEM = ROOT / "models" / "systems" / "palpation.toml"
MODES = {"deterministic": [], "sequential real time": ["--real-time"], "haptic loop": ["--haptic-loop"],
         "concurrent real time": ["--concurrent", "--real-time"]}


SWITCH_WINDOW = (-0.01, 0.1)  # s around a change of coarse.active_region: "at a region switch"


def steal() -> tuple[float, float]:
    """(seconds the hypervisor took from this machine's CPUs, seconds of CPU time in all) since boot, from
    /proc/stat (steal is its eighth field), or NaN where there is none."""
    try:
        fields = Path("/proc/stat").read_text().splitlines()[0].split()[1:]
    except OSError:
        return math.nan, math.nan
    tick = os.sysconf("SC_CLK_TCK")
    return int(fields[7]) / tick, sum(int(x) for x in fields[:8]) / tick


def run(system: Path, folder: Path, args: list, seconds: float) -> dict:
    env = dict(os.environ, OPENBLAS_NUM_THREADS="1", OMP_NUM_THREADS="1", MKL_NUM_THREADS="1")
    before = steal()
    subprocess.run([CLI, "run", str(system), "--out", str(folder), "--stop-time", str(seconds)] + args,
                   check=True, env=env, capture_output=True, text=True)
    after = steal()
    from orchestrator.recorders import read_signals

    header, data = read_signals(folder / "signals.csv")
    region = data[:, header.index("coarse.active_region")]
    switches = data[1:, 0][np.diff(region) != 0]
    return {"timing": json.loads((folder / "timing.json").read_text()), "switches": switches,
            "force": data[:, header.index("device.rendered_force[3]")],
            "steal": (after[0] - before[0]) / max(after[1] - before[1], 1e-9)}


def at_switches(loop: dict, switches) -> tuple[float, float]:
    """(worst lateness, worst data age) of the device's steps within SWITCH_WINDOW of a region switch, s,
    from the loop's trace; NaN without a switch or a trace."""
    trace = loop.get("trace") if loop else None
    if trace is None or not len(switches):
        return math.nan, math.nan
    t = trace["start"] + trace["every"] * np.arange(len(trace["lateness_max"]))
    near = np.zeros(t.size, dtype=bool)
    for s in switches:  # an entry covers [t, t + every]
        near |= (t + trace["every"] > s + SWITCH_WINDOW[0]) & (t < s + SWITCH_WINDOW[1])
    if not near.any():
        return math.nan, math.nan
    return (float(np.max(np.asarray(trace["lateness_max"])[near])),
            float(np.max(np.asarray(trace["age_max"])[near])) if trace["age_max"] else math.nan)


def ms(p: dict, key: str) -> str:
    value = p.get(key, float("nan")) if p else float("nan")
    return "-" if value != value else f"{1e3 * value:.2f}"


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=60.0)
    parser.add_argument("--bodies", nargs="+", default=["paper", "large"], choices=["paper", "large"])
    parser.add_argument("--out", type=Path, default=ROOT / "results" / "benchmarks" / "latency.md")
    args = parser.parse_args()
    started = datetime.now(timezone.utc)
    subprocess.run([CLI, "build", "--no-validate"], check=True, capture_output=True)
    runs = {}
    with tempfile.TemporaryDirectory() as folder:
        folder = Path(folder)
        for body in args.bodies:
            system, modes = SYSTEM, MODES
            if body == "large":
                system = folder / "large.toml"
                system.write_text(large_description(folder))
                modes = {k: v for k, v in MODES.items() if k != "concurrent real time"}
            runs[body] = {name: run(system, folder / f"{body}{i}", extra, args.seconds)
                          for i, (name, extra) in enumerate(modes.items())}
    write(args.out, runs, args.seconds, started)
    print(args.out.read_text())


def write(path: Path, bodies: dict, seconds: float, started: datetime):
    lines = [
        "# Real time: device lateness, data age, rendered force",
        "",
        f"Measured {started:%Y-%m-%d %H:%M} UTC on {platform.node()} ({os.cpu_count()} cores, Python {platform.python_version()}), "
        f"BLAS on one thread, by `.venv/bin/python tests/benchmarks/bench_latency.py --seconds {seconds:g}`: "
        f"{seconds:g} s of models/systems/palpation.toml (the paper's body: device 4 kHz, fine 1 kHz, coarse 100 Hz) "
        "and of models/systems/large.toml (36k parent DOFs: coarse 10 Hz), each mode a fresh process, one sitting. "
        "The machine is shared; compare within this file only.",
        "",
        "| body | mode | lateness p50 / p99 / p99.9 / max, ms | tool data age p50 / p99 / max, ms | tool data late p50 / p99 / max, ms "
        "| at a switch: lateness / data age max, ms | master's misses (coarse / fine) | force RMS diff "
        "| CPU master / loop / other workers, s | stolen | set-up, s |",
        "|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for body, runs in bodies.items():
        lines += _rows(body, runs)
    _footer(lines)
    path.write_text("\n".join(lines))


def _rows(body: str, runs: dict) -> list:
    reference, rows = runs["deterministic"]["force"], []
    for name, r in runs.items():
        t = r["timing"]
        rt = t.get("real_time", {})
        loop = rt.get("on_the_clock", {}).get("device")
        lateness = loop["lateness"] if loop else rt.get("master_lag")
        late = " / ".join(ms(lateness, k) for k in ("p50", "p99", "p99.9", "max")) if lateness else "-"
        age = " / ".join(ms(loop["input_age"], k) for k in ("p50", "p99", "max")) if loop else "0 (waits)"
        delay = " / ".join(ms(loop["input_delay"], k) for k in ("p50", "p99", "max")) if loop else "-"
        misses = rt.get("deadline_misses")
        fine = sum(v for u, v in misses.items() if u.startswith("fine")) if misses else None
        missed = f"{misses['coarse']} / {fine}" if misses else "-"
        f = r["force"]
        same = f.shape == reference.shape
        diff = np.sqrt(np.mean((f - reference) ** 2)) / np.sqrt(np.mean(reference ** 2)) if same else float("nan")
        cpu = f"{t['cpu_seconds']:.1f} / {loop['cpu_seconds']:.1f}" if loop else f"{t['cpu_seconds']:.1f} / -"
        workers = [v["worker_cpu_seconds"] for v in t["units"].values() if v.get("worker_cpu_seconds") is not None]
        cpu += f" / {sum(workers):.1f}" if workers else " / -"
        switch = " / ".join("-" if x != x else f"{1e3 * x:.2f}" for x in at_switches(loop, r["switches"]))
        stolen = "-" if r["steal"] != r["steal"] else f"{100 * r['steal']:.1f}%"
        rows.append(f"| {body} | {name} | {late} | {age} | {delay} | {switch if loop else '-'} | {missed} | "
                    f"{100 * diff:.2f}% | {cpu} | {stolen} | {t['setup_seconds']:.1f} |")
    return rows


def _footer(lines: list):
    lines += [
        "",
        "Lateness: the device step's start on the wall clock minus its scheduled start (sequential: the master's "
        "lag at each tick, as the device steps inside it). Tool data age: the device's simulated time minus the "
        "time its newest tool data were due for; late: when they arrived minus when they were due, on the wall "
        "clock. Misses: the master's ticks that ended later than the unit's own step after they were due. Force "
        "RMS diff: device.rendered_force[3] against the deterministic run, sampled every 5 ms. CPU: the master's "
        "process, the device loop's worker, and the other workers together (concurrent execution; each is in "
        "timing.json's units as worker_cpu_seconds). At a switch: the "
        "worst lateness and data age of the device's steps from 10 ms before to 100 ms after each change of "
        "coarse.active_region (from the loop's trace: the worst of every 10 ms). Stolen: the share of the "
        "machine's CPU time its hypervisor took during the run (/proc/stat), which no process here can have back.",
        "",
        "Goal (issue 20): lateness p99.9 at most 1 ms, no device step later than 2 ms at a region switch, force "
        "within 2% RMS.",
        "",
    ]


if __name__ == "__main__":
    main()
