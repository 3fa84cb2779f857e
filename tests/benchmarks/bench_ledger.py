"""The cost ledger: where each unit's time goes, its numerical work against everything else, per body.

Run:  .venv/bin/python tests/benchmarks/bench_ledger.py [--bodies paper,organ,large] [--seconds 3,1,1]
Writes results/benchmarks/ledger.md (and prints it). Not a test: the figures depend on the machine and
its load; read the ratios of one sitting.

Each body's system runs in this process, sequential, BLAS on one thread, through its FMUs (built when
missing: the paper's into fmus/build, the organ's into fmus/build/organ, the large body's into a
temporary folder). Per unit, from the run's timing.json and from wrappers around the numerical kernels:

- time in the unit: its steps and the values read from and written to it (the FMI call, the facade,
  the unit's Python and its numerical work; an output computed when read, like the tool port's free
  step, counts here);
- numerical work: the solves of every factorization (models.fe.solvers: dense inverse, SuperLU,
  cholespy, Cholesky), the symmetric dense products and every sparse matrix product, timed where they
  are called; the small dense port products (n x n, numpy's @ on arrays) are not caught and count as
  the rest;
- the unit's Python: the time in the unit's own methods (models/units, outermost call; bench_realtime.Layers)
  less its numerical work: its arithmetic in Python, copies, the small port products;
- facade and FMI calls: the rest of the time in the unit (the FMU's Python facade, pythonfmu's C++ and
  ctypes, the values' conversions);
- the floor: the bytes the unit's numerical work streams per step (each matrix's size, counted once per
  call; cholespy's factor is not visible, so its solves add none) over the memory bandwidth of a large matrix-vector product measured in the same sitting: what
  the products would cost if they ran at the machine's memory speed and nothing else took time.

The master and its recorders are the stepping loop less the time in every unit.
"""

import argparse
import json
import os
import sys
import tempfile
import time
from collections import Counter
from datetime import datetime, timezone
from pathlib import Path

for _name in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):  # one core: BLAS too
    os.environ.setdefault(_name, "1")

import numpy as np  # noqa: E402
import scipy.sparse as sp  # noqa: E402

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT))

from tests.benchmarks.bench_fe import machine  # noqa: E402

SYSTEMS = ROOT / "models" / "systems"
BODIES = ("paper", "organ", "large", "xlarge")
SECONDS = {"paper": 3.0, "organ": 1.0, "large": 1.0, "xlarge": 1.0}


class Kernels:
    """Wall time and bytes of the numerical kernels, by the unit that called them: ``calling()``, the
    unit whose FMI call is under way (bench_realtime.Layers.current) or None."""

    def __init__(self, calling):
        self.seconds, self.bytes, self.calls = Counter(), Counter(), Counter()
        self.calling = calling

    def _wrap(self, fn, size):
        def timed(obj, *args, **kwargs):
            t0 = time.perf_counter()
            try:
                return fn(obj, *args, **kwargs)
            finally:
                unit = self.calling()
                if unit is not None:
                    self.seconds[unit] += time.perf_counter() - t0
                    self.bytes[unit] += size(obj)
                    self.calls[unit] += 1
        return timed

    def install(self):
        """Wrap the kernels; returns the undo."""
        from models.fe import solvers

        undo = []

        def patch(owner, name, size):
            original = owner.__dict__[name]
            setattr(owner, name, self._wrap(original, size))
            undo.append(lambda: setattr(owner, name, original))

        # BLAS's symmetric products read one triangle of the matrix
        patch(solvers._DenseInverse, "solve",
              lambda obj: _bytes_of(obj._single if obj._single is not None else obj._inverse) // 2)
        patch(solvers._DenseSymmetric, "__call__", lambda obj: _bytes_of(obj._a) // 2)
        patch(solvers._SuperLU, "solve", lambda obj: _lu_bytes(obj._lu))
        patch(solvers._DenseCholesky, "solve", lambda obj: _bytes_of(obj._c[0]) // 2)
        patch(solvers._Cholespy, "solve", lambda obj: 0)  # its factor stays inside cholespy: bytes unknown
        patch(sp._base._spbase, "_matmul_dispatch", _bytes_of)

        return lambda: [u() for u in reversed(undo)]


def _bytes_of(x) -> int:
    if x is None:
        return 0
    if sp.issparse(x):
        x = x.tocsr() if x.format not in ("csr", "csc") else x
        return int(x.data.nbytes + x.indices.nbytes + x.indptr.nbytes)
    return int(getattr(x, "nbytes", 0))


def _lu_bytes(lu) -> int:
    if lu is None:
        return 0
    return sum(_bytes_of(getattr(lu, part, None)) for part in ("L", "U"))


def bandwidth(n: int = 4096, rounds: int = 5) -> float:
    """Bytes per second of a dense matrix-vector product far larger than the caches (the floor's speed)."""
    A, x = np.random.default_rng(0).random((n, n)), np.ones(n)
    best = np.inf
    for _ in range(rounds):
        t0 = time.perf_counter()
        A @ x
        best = min(best, time.perf_counter() - t0)
    return A.nbytes / best


def description(body: str, scratch: Path) -> Path:
    """The body's shipped system, with its FMUs built when missing (by the CLI, in a process of its own:
    this one has loaded FMUs, whose copy of pythonfmu3 cannot build); a path to a description to run."""
    import subprocess

    from tests.benchmarks.large_build import CLI, large_description

    if body == "large":
        path = scratch / "large.toml"
        path.write_text(large_description(scratch))
        return path
    out, config = (ROOT / "fmus" / "build", []) if body == "paper" else (
        ROOT / "fmus" / "build" / body, ["--config", str(ROOT / "models" / "bodies" / f"{body}.toml")])
    if not all((out / f"{n}.fmu").is_file() for n in ("CoarseMesh", "FineMesh", "HapticDevice")):
        subprocess.run([CLI, "build", *config, "--out", str(out), "--no-validate"], check=True, capture_output=True)
    return SYSTEMS / ("palpation.toml" if body == "paper" else f"{body}.toml")


def measure(body: str, seconds: float, scratch: Path) -> dict:
    from orchestrator.run import run_system

    path = description(body, scratch)
    from tests.benchmarks.bench_realtime import Layers

    layers = Layers()
    kernels = Kernels(lambda: layers.current)
    undo = [kernels.install(), layers.install()]
    try:
        folder = run_system(path, out=scratch / f"{body}-run", stop_time=seconds, progress=False)
    finally:
        for u in undo:
            u()
    timing = json.loads((folder / "timing.json").read_text())
    units = {}
    for unit, t in timing["units"].items():
        inside = t["step_seconds"] + t["exchange_seconds"]
        model = layers.time[(unit, "model", "step")] + layers.time[(unit, "model", "exchange")]
        units[unit] = {"steps": t["steps"], "inside": inside, "numerical": kernels.seconds[unit], "model": model,
                       "bytes": kernels.bytes[unit], "kernel_calls": kernels.calls[unit]}
    return {"seconds": seconds, "setup": timing["setup_seconds"], "loop": timing["loop_seconds"],
            "loop_real_time_factor": timing["loop_real_time_factor"], "units": units}


def table(results: dict, speed: float) -> list[str]:
    lines = ["| body | unit | steps | in the unit, us/step | numerical work | the unit's Python | facade and FMI calls | "
             "floor | in the unit, s per simulated s | numerical, s per simulated s |",
             "|---|---|---:|---:|---:|---:|---:|---:|---:|---:|"]
    summary = ["| body | simulated (s) | set-up (s) | loop (s) | loop, times real time | units (s) | "
               "of which numerical (s) | master and recorders (s) |", "|---|---:|---:|---:|---:|---:|---:|---:|"]
    for body, r in results.items():
        inside_all = sum(u["inside"] for u in r["units"].values())
        numerical_all = sum(u["numerical"] for u in r["units"].values())
        summary.append(f"| {body} | {r['seconds']:g} | {r['setup']:.2f} | {r['loop']:.2f} | "
                       f"{r['loop_real_time_factor']:.2f} | {inside_all:.2f} | {numerical_all:.2f} | "
                       f"{r['loop'] - inside_all:.2f} |")
        for unit, u in r["units"].items():
            if not u["steps"]:
                lines.append(f"| {body} | {unit} | 0 | - | - | - | - | - | - | - |")
                continue
            per = 1e6 / u["steps"]
            floor = u["bytes"] / speed * per
            python = max(u["model"] - u["numerical"], 0.0)
            lines.append(f"| {body} | {unit} | {u['steps']} | {u['inside'] * per:.1f} | {u['numerical'] * per:.1f} | "
                         f"{python * per:.1f} | {(u['inside'] - u['numerical'] - python) * per:.1f} | {floor:.1f} | "
                         f"{u['inside'] / r['seconds']:.3f} | {u['numerical'] / r['seconds']:.3f} |")
    return summary + [""] + lines


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--bodies", default=",".join(BODIES))
    parser.add_argument("--seconds", default=None, help="simulated seconds per body, comma separated "
                        f"(default {', '.join(f'{b} {s:g}' for b, s in SECONDS.items())})")
    parser.add_argument("--out", default=str(ROOT / "results" / "benchmarks" / "ledger.md"))
    args = parser.parse_args(argv)
    bodies = [b.strip() for b in args.bodies.split(",") if b.strip()]
    unknown = set(bodies) - set(BODIES)
    if unknown:
        parser.error(f"unknown bodies {sorted(unknown)}; known: {', '.join(BODIES)}")
    seconds = [float(s) for s in args.seconds.split(",")] if args.seconds else [SECONDS[b] for b in bodies]
    if len(seconds) != len(bodies):
        parser.error("--seconds needs one value per body")
    from threadpoolctl import threadpool_limits

    started = datetime.now(timezone.utc).strftime("%Y-%m-%d %H:%M UTC")
    results = {}
    with threadpool_limits(limits=1), tempfile.TemporaryDirectory(prefix="ledger_") as scratch:
        speed = bandwidth()
        for body, s in zip(bodies, seconds):
            print(f"{body}: {s:g} s simulated ...", file=sys.stderr, flush=True)
            results[body] = measure(body, s, Path(scratch))
        speed = min(speed, bandwidth())  # measured before and after: the slower of the two
    text = "\n".join([
        "# The cost ledger", "",
        f"Machine: {machine()}. Started {started}. BLAS on one thread, sequential runs in one process.",
        f"Command: `.venv/bin/python tests/benchmarks/bench_ledger.py --bodies {','.join(bodies)} "
        f"--seconds {','.join(f'{s:g}' for s in seconds)}`.",
        f"Memory bandwidth of a 4096 x 4096 matrix-vector product in this sitting: {speed / 1e9:.2f} GB/s (the floor's speed).",
        "",
        "What each part is: tests/benchmarks/bench_ledger.py's docstring. \"In the unit\" is the unit's steps and",
        "the values read from and written to it; numerical work is its solves and large products; the unit's",
        "Python is the rest of its own methods (models/units); facade and FMI calls what remains; the floor is",
        "its products' bytes at the memory bandwidth. Per-step columns in us.",
        "", *table(results, speed), ""])
    Path(args.out).write_text(text)
    print(text)


if __name__ == "__main__":
    main()
