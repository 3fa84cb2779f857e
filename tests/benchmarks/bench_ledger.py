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
- the rest: the unit's time less its numerical work (FMI calls, Python, copies);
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
BODIES = ("paper", "organ", "large")
SECONDS = {"paper": 3.0, "organ": 1.0, "large": 1.0}


class Kernels:
    """Wall time and bytes of the numerical kernels, by the unit that called them (``current``, set by
    the wrapped slaves around each of their calls)."""

    def __init__(self):
        self.seconds, self.bytes, self.calls = Counter(), Counter(), Counter()
        self.current = None

    def _wrap(self, fn, size):
        def timed(obj, *args, **kwargs):
            t0 = time.perf_counter()
            try:
                return fn(obj, *args, **kwargs)
            finally:
                if self.current is not None:
                    self.seconds[self.current] += time.perf_counter() - t0
                    self.bytes[self.current] += size(obj)
                    self.calls[self.current] += 1
        return timed

    def install(self):
        """Wrap the kernels and orchestrator.run's TimedSlave (so the unit calling is known); returns the undo."""
        from models.fe import solvers
        from orchestrator import run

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

        kernels, base = self, run.TimedSlave

        class Attributed(base):
            def __init__(self, slave):
                super().__init__(slave)
                step, name = self.do_step, slave.name

                def do_step(t, h):
                    kernels.current = name
                    try:
                        return step(t, h)
                    finally:
                        kernels.current = None
                self.do_step = do_step
                self._name = name

            def _attributed(self, fn):
                def call(*args):
                    kernels.current = self._name
                    try:
                        return fn(*args)
                    finally:
                        kernels.current = None
                return call

            def get_values(self, vtype, refs):
                return self._attributed(super().get_values)(vtype, refs)

            def set_values(self, vtype, refs, values):
                return self._attributed(super().set_values)(vtype, refs, values)

            def getter(self, vtype, refs):
                return self._attributed(super().getter(vtype, refs))

            def setter(self, vtype, refs):
                return self._attributed(super().setter(vtype, refs))

        run.TimedSlave = Attributed
        undo.append(lambda: setattr(run, "TimedSlave", base))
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
    """The body's shipped system, with its FMUs built when missing; a path to a description to run."""
    from fmus.build import build_all, load_config

    if body == "paper":
        if not all((ROOT / "fmus" / "build" / f"{n}.fmu").is_file() for n in ("CoarseMesh", "FineMesh", "HapticDevice")):
            build_all(load_config(None), ROOT / "fmus" / "build")
        return SYSTEMS / "palpation.toml"
    if body == "organ":
        out = ROOT / "fmus" / "build" / "organ"
        if not all((out / f"{n}.fmu").is_file() for n in ("CoarseMesh", "FineMesh", "HapticDevice")):
            build_all(load_config(ROOT / "models" / "bodies" / "organ.toml"), out,
                      names=["CoarseMesh", "FineMesh", "HapticDevice"])
        return SYSTEMS / "organ.toml"
    from tests.benchmarks.large_build import large_description

    path = scratch / "large.toml"
    path.write_text(large_description(scratch))
    return path


def measure(body: str, seconds: float, scratch: Path) -> dict:
    from orchestrator.run import run_system

    path = description(body, scratch)
    kernels = Kernels()
    undo = kernels.install()
    try:
        folder = run_system(path, out=scratch / f"{body}-run", stop_time=seconds, progress=False)
    finally:
        undo()
    timing = json.loads((folder / "timing.json").read_text())
    units = {}
    for unit, t in timing["units"].items():
        inside = t["step_seconds"] + t["exchange_seconds"]
        units[unit] = {"steps": t["steps"], "inside": inside, "numerical": kernels.seconds[unit],
                       "bytes": kernels.bytes[unit], "kernel_calls": kernels.calls[unit]}
    return {"seconds": seconds, "setup": timing["setup_seconds"], "loop": timing["loop_seconds"],
            "loop_real_time_factor": timing["loop_real_time_factor"], "units": units}


def table(results: dict, speed: float) -> list[str]:
    lines = ["| body | unit | steps | in the unit, us/step | numerical work, us/step | the rest, us/step | "
             "floor, us/step | in the unit, s per simulated s | numerical, s per simulated s |",
             "|---|---|---:|---:|---:|---:|---:|---:|---:|"]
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
                lines.append(f"| {body} | {unit} | 0 | - | - | - | - | - | - |")
                continue
            per = 1e6 / u["steps"]
            floor = u["bytes"] / speed * per
            lines.append(f"| {body} | {unit} | {u['steps']} | {u['inside'] * per:.1f} | {u['numerical'] * per:.1f} | "
                         f"{(u['inside'] - u['numerical']) * per:.1f} | {floor:.1f} | {u['inside'] / r['seconds']:.3f} | "
                         f"{u['numerical'] / r['seconds']:.3f} |")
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
        "the values read from and written to it; numerical work is its solves and large products; the rest is",
        "FMI calls, Python and copies; the floor is its products' bytes at the memory bandwidth.",
        "", *table(results, speed), ""])
    Path(args.out).write_text(text)
    print(text)


if __name__ == "__main__":
    main()
