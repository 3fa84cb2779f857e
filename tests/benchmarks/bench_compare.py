"""This tree against an earlier commit, through FMI, in one sitting: the palpation system's stepping loop.

Run:  .venv/bin/python tests/benchmarks/bench_compare.py REV [--rates 1000,4000,8000] [--repeats 3]

The host's speed drifts by 2x over a day, so a number measured in another session does not compare;
this checks REV out into a temporary worktree, builds its FMUs there, and runs REV's and this tree's
palpation.toml alternately (each with its own code and FMUs, in its own process), keeping the fastest
stepping loop (timing.json's loop_seconds) of each, and the longest tick of the master over all runs
(an observer times each tick, about 0.2 us, alike in both). Prints a table; writes nothing in the tree.
"""

import argparse
import json
import os
import re
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]

# Runs in the tree under test (its orchestrator on PYTHONPATH): the run, each tick of its master timed
# by this tree's tick_timer, loaded by its path (argv[3]).
DRIVER = """
import importlib.util, json, sys
from orchestrator import master
from orchestrator.run import run_system
spec = importlib.util.spec_from_file_location("tick_timer", sys.argv[3])
tick_timer = importlib.util.module_from_spec(spec)
spec.loader.exec_module(tick_timer)
with tick_timer.timed_masters(master.Master) as ticks:
    out = run_system(sys.argv[1], out=sys.argv[2], progress=False)
print(json.dumps({"loop": json.loads((out / "timing.json").read_text())["loop_seconds"],
                  "longest": max(dt for dt, _ in ticks)}))
"""
TICK_TIMER = Path(__file__).resolve().parent / "tick_timer.py"


def run_loop(tree: Path, device_hz: float, out: Path) -> dict:
    """Loop seconds ("loop") and longest tick ("longest", s) of one run of ``tree``'s palpation system
    with the device at ``device_hz``."""
    text = (tree / "models" / "systems" / "palpation.toml").read_text()
    text = text.replace('"../../fmus/build/', f'"{tree / "fmus" / "build"}/')
    text, n = re.subn(r"\nstep = 0\.00025\n", f"\nstep = {1.0 / device_hz:g}\n", text)
    if n != 1:
        raise SystemExit(f"{tree}: palpation.toml has no device step of 0.00025 s to replace")
    system = out.with_suffix(".toml")
    system.write_text(text)
    env = dict(os.environ, PYTHONPATH=str(tree), OPENBLAS_NUM_THREADS="1", OMP_NUM_THREADS="1")
    done = subprocess.run([sys.executable, "-c", DRIVER, str(system), str(out), str(TICK_TIMER)], cwd=tree, env=env,
                          capture_output=True, text=True)
    if done.returncode != 0:
        raise SystemExit(f"{tree}: the run failed:\n{done.stderr[-2000:]}")
    return json.loads(done.stdout.strip().splitlines()[-1])


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("rev", help="the commit to compare against (anything git rev-parse takes)")
    parser.add_argument("--rates", default="1000,4000,8000", help="device rates, Hz")
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args()
    rev = subprocess.run(["git", "rev-parse", "--short", args.rev], cwd=ROOT, capture_output=True, text=True,
                         check=True).stdout.strip()
    work = Path(tempfile.mkdtemp(prefix="norton_compare_"))
    old = work / "tree"
    try:
        subprocess.run(["git", "worktree", "add", "--detach", str(old), rev], cwd=ROOT, check=True,
                       capture_output=True)
        env = dict(os.environ, PYTHONPATH=str(old))
        print(f"building {rev}'s FMUs ...", flush=True)
        subprocess.run([sys.executable, "-m", "orchestrator.cli", "build", "--no-validate"], cwd=old, env=env,
                       check=True, capture_output=True)
        subprocess.run([sys.executable, "-m", "orchestrator.cli", "build", "--no-validate"], cwd=ROOT,
                       check=True, capture_output=True)  # this tree's, current
        rates = [float(r) for r in args.rates.split(",")]
        best, longest = {}, {}
        for k in range(args.repeats):
            for hz in rates:
                for name, tree in ((rev, old), ("this tree", ROOT)):
                    got = run_loop(tree, hz, work / f"{name.replace(' ', '_')}_{hz:g}_{k}")
                    best[name, hz] = min(best.get((name, hz), got["loop"]), got["loop"])
                    longest.setdefault((name, hz), []).append(got["longest"])
                    print(f"  {name:>10} {hz / 1e3:g} kHz: loop {got['loop']:.3f} s, longest tick "
                          f"{1e3 * got['longest']:.1f} ms", flush=True)
        print(f"\nFastest of {args.repeats} alternated runs, stepping loop of 3 s simulated (s), and the range "
              "of the longest tick (ms):\n")
        print(f"| device | {rev} | this tree | this tree / {rev} | longest tick, {rev} | longest tick, this tree |\n"
              "|---:|---:|---:|---:|---:|---:|")
        for hz in rates:
            a, b = best[rev, hz], best["this tree", hz]
            spans = [f"{1e3 * min(longest[n, hz]):.1f}-{1e3 * max(longest[n, hz]):.1f}" for n in (rev, "this tree")]
            print(f"| {hz / 1e3:g} kHz | {a:.3f} | {b:.3f} | {b / a:.2f} | {spans[0]} | {spans[1]} |")
    finally:
        subprocess.run(["git", "worktree", "remove", "--force", str(old)], cwd=ROOT, capture_output=True)
        shutil.rmtree(work, ignore_errors=True)


if __name__ == "__main__":
    main()
