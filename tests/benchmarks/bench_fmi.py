"""FMI 3 array ports against FMI 2 scalar ports, in one sitting: the paper's body, palpation.toml.

Run:  .venv/bin/python tests/benchmarks/bench_fmi.py [--repeats 3] [--out results/benchmarks/fmi.md]

Builds the four FMUs both ways (`norton-cosim build` and `--fmi 2`) into a temporary folder, then runs
each build's palpation.toml alternately, each run in a fresh process with BLAS on one thread, and keeps
the fastest of each figure:

- model description size of each FMU (exact, not timed);
- the description check: reading the FMUs' model descriptions and resolving the links (check_system),
  and the whole `run --check-only` (that, plus instantiating and configuring every unit), in process;
  and the wall time of the `norton-cosim run --check-only` command;
- a whole 3 s run: set-up, stepping loop, the run's own wall time (timing.json), and the wall time of
  the `norton-cosim run` command (Python's start, imports, figures included);
- FMI calls (gets, sets, steps) per fine step (1 ms), counted at the slave adapter.
"""

import argparse
import json
import os
import platform
import subprocess
import sys
import tempfile
import time
import zipfile
from datetime import date
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
CLI = [str(Path(sys.executable).parent / "norton-cosim")]  # the command as a user runs it

CHECK = """
import json, sys, time
t0 = time.perf_counter()
from orchestrator.opening import check_system, check_units
t1 = time.perf_counter()
desc, system = check_system(sys.argv[1])
t2 = time.perf_counter()
check_units(sys.argv[1])
t3 = time.perf_counter()
print(json.dumps({"imports": t1 - t0, "resolve": t2 - t1, "check_only": t3 - t2, "links": len(system.links)}))
"""

COUNT = """
import collections, json, sys
from orchestrator import fmi
calls = collections.Counter()
for name in ("getter", "setter"):
    make = getattr(fmi.FmuSlave, name)
    def counted(self, vtype, refs, make=make, name=name):
        f = make(self, vtype, refs)
        def call(*args):
            calls[name] += 1
            return f(*args)
        return call
    setattr(fmi.FmuSlave, name, counted)
for name in ("get_values", "set_values"):
    plain = getattr(fmi.FmuSlave, name)
    def counted(self, *args, plain=plain, name=name):
        calls[name] += 1
        return plain(self, *args)
    setattr(fmi.FmuSlave, name, counted)
init = fmi.FmuSlave.__init__
def counting_init(self, *args, **kwargs):
    init(self, *args, **kwargs)
    step = self.do_step
    def do_step(t, h):
        calls["do_step"] += 1
        return step(t, h)
    self.do_step = do_step
fmi.FmuSlave.__init__ = counting_init
from orchestrator.run import run_system
out = run_system(sys.argv[1], out=sys.argv[2], progress=False)
steps = json.loads((out / "timing.json").read_text())["units"]
fine = steps["fine0"]["steps"] + steps["fine1"]["steps"]
print(json.dumps({k: v / fine for k, v in calls.items()} | {"fine_steps": fine}))
"""


def env():
    return dict(os.environ, PYTHONPATH=str(ROOT), OPENBLAS_NUM_THREADS="1", OMP_NUM_THREADS="1",
                MKL_NUM_THREADS="1")


def system_for(folder: Path) -> Path:
    text = (ROOT / "models" / "systems" / "palpation.toml").read_text().replace('"../../fmus/build/', f'"{folder}/')
    path = folder / "palpation.toml"
    path.write_text(text)
    return path


def run(args, cwd, **kw):
    t0 = time.perf_counter()
    done = subprocess.run(args, cwd=cwd, env=env(), capture_output=True, text=True, **kw)
    wall = time.perf_counter() - t0
    if done.returncode != 0:
        raise SystemExit(f"{' '.join(map(str, args))} failed:\n{done.stderr[-2000:]}")
    return wall, done.stdout


def description_bytes(fmu: Path) -> int:
    with zipfile.ZipFile(fmu) as z:
        return z.getinfo("modelDescription.xml").file_size


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--out", type=Path, default=ROOT / "results" / "benchmarks" / "fmi.md")
    args = parser.parse_args()
    with tempfile.TemporaryDirectory(prefix="bench_fmi_") as tmp:
        tmp = Path(tmp)
        builds, best = {}, {}
        for fmi in (3, 2):
            folder = tmp / f"fmi{fmi}"
            build_wall, _ = run(CLI + ["build", "--no-validate", "--fmi", str(fmi), "--out", str(folder)], ROOT)
            builds[fmi] = folder
            best[fmi] = {"build": build_wall, "sizes": {p.stem: description_bytes(p) for p in sorted(folder.glob("*.fmu"))}}
        for r in range(args.repeats):
            for fmi, folder in builds.items():
                system = system_for(folder)
                b = best[fmi]
                _, out = run([sys.executable, "-c", CHECK, str(system)], folder)
                for key, value in json.loads(out.strip().splitlines()[-1]).items():
                    b[key] = value if key == "links" else min(b.get(key, 1e9), value)
                wall, _ = run(CLI + ["run", str(system), "--check-only"], folder)
                b["check_cli"] = min(b.get("check_cli", 1e9), wall)
                out_dir = tmp / f"run{fmi}-{r}"
                wall, _ = run(CLI + ["run", str(system), "--out", str(out_dir)], folder)
                timing = json.loads((out_dir / "timing.json").read_text())
                for key, value in (("run_cli", wall), ("setup", timing["setup_seconds"]),
                                   ("loop", timing["loop_seconds"]), ("run_wall", timing["wall_seconds"])):
                    b[key] = min(b.get(key, 1e9), value)
                print(f"repeat {r + 1}, FMI {fmi}: loop {timing['loop_seconds']:.2f} s, command {wall:.2f} s",
                      file=sys.stderr)
        for fmi, folder in builds.items():
            _, out = run([sys.executable, "-c", COUNT, str(system_for(folder)), str(tmp / f"count{fmi}")], folder)
            best[fmi]["calls"] = json.loads(out.strip().splitlines()[-1])
    write_table(best, args)


def write_table(best, args):
    b3, b2 = best[3], best[2]
    calls = lambda b: sum(v for k, v in b["calls"].items() if k != "fine_steps")  # noqa: E731
    rows = [("FineMesh model description", f"{b3['sizes']['FineMesh'] / 1e3:,.0f} kB",
             f"{b2['sizes']['FineMesh'] / 1e3:,.0f} kB", b2["sizes"]["FineMesh"] / b3["sizes"]["FineMesh"]),
            ("CoarseMesh model description", f"{b3['sizes']['CoarseMesh'] / 1e3:,.0f} kB",
             f"{b2['sizes']['CoarseMesh'] / 1e3:,.0f} kB", b2["sizes"]["CoarseMesh"] / b3["sizes"]["CoarseMesh"]),
            ("links the description resolves to", f"{b3['links']:,}", f"{b2['links']:,}", b2["links"] / b3["links"]),
            ("build of the four FMUs (`build --no-validate`)", f"{b3['build']:.1f} s", f"{b2['build']:.1f} s",
             b2["build"] / b3["build"]),
            ("description check: read + resolve (in process)", f"{b3['resolve']:.3f} s", f"{b2['resolve']:.3f} s",
             b2["resolve"] / b3["resolve"]),
            ("`run --check-only` (in process: + configure every unit)", f"{b3['check_only']:.3f} s",
             f"{b2['check_only']:.3f} s", b2["check_only"] / b3["check_only"]),
            ("`norton-cosim run --check-only` command", f"{b3['check_cli']:.2f} s", f"{b2['check_cli']:.2f} s",
             b2["check_cli"] / b3["check_cli"]),
            ("set-up of a run (timing.json)", f"{b3['setup']:.2f} s", f"{b2['setup']:.2f} s", b2["setup"] / b3["setup"]),
            ("stepping loop of a 3 s run", f"{b3['loop']:.2f} s", f"{b2['loop']:.2f} s", b2["loop"] / b3["loop"]),
            ("the run's wall time (timing.json)", f"{b3['run_wall']:.2f} s", f"{b2['run_wall']:.2f} s",
             b2["run_wall"] / b3["run_wall"]),
            ("`norton-cosim run` command, whole", f"{b3['run_cli']:.2f} s", f"{b2['run_cli']:.2f} s",
             b2["run_cli"] / b3["run_cli"]),
            ("FMI calls per fine step (gets, sets, steps)", f"{calls(b3):.1f}", f"{calls(b2):.1f}",
             calls(b2) / calls(b3))]
    lines = [f"# FMI 3 array ports against FMI 2 scalar ports", "",
             f"{date.today()}, {platform.node()} ({os.cpu_count()} cores, Python {platform.python_version()}), BLAS on "
             f"one thread; `.venv/bin/python tests/benchmarks/bench_fmi.py --repeats {args.repeats}` (best of "
             f"{args.repeats}, the two builds alternating). The paper's body (135-DOF region port), "
             "`models/systems/palpation.toml` (3 s, device 4 kHz).", "",
             "| | FMI 3 (default build) | FMI 2 (`--fmi 2`) | FMI 2 / FMI 3 |", "|---|---|---|---|"]
    lines += [f"| {name} | {a} | {b} | {ratio:.2f} |" for name, a, b, ratio in rows]
    whole = b3["run_wall"] / b3["loop"]
    lines += ["", f"Targets (issue 19): the check under 0.5 s: read + resolve {b3['resolve']:.3f} s, with every unit "
              f"configured {b3['check_only']:.3f} s, the command (with Python's start and imports) "
              f"{b3['check_cli']:.2f} s. A whole 3 s run under 2x its stepping loop: the run's wall time is "
              f"{whole:.2f}x its loop (the command, figures included, {b3['run_cli'] / b3['loop']:.2f}x).",
              "", "FMI calls per fine step, by kind (FMI 3 / FMI 2): " + ", ".join(
                  f"{k} {b3['calls'].get(k, 0):.2f} / {b2['calls'].get(k, 0):.2f}" for k in sorted(b3["calls"])
                  if k != "fine_steps")]
    args.out.write_text("\n".join(lines) + "\n")
    print("\n".join(lines))


if __name__ == "__main__":
    main()
