"""The large body's coarse matrix (issue 20): SuperLU against cholespy, and what the FMUs choose.

Run:  .venv/bin/python tests/benchmarks/bench_large_solve.py [--out results/benchmarks/large_solve.md]

The effective matrix M + dt/2 C + dt^2/4 K of models/bodies/large.toml's whole block (20 x 16 x 8 Hex20
bricks of 2 cm, soft tissue, bottom face fixed, dt = 0.1 s as models/systems/large.toml's coarse step),
factored once by each method (a factorization takes tens of seconds here) and solved --steps times,
BLAS on one thread. "sized" is the FMUs' choice (fmus/facade.py: FMU_FACTORIZATION).
"""

import argparse
import os
import platform
import sys
import time
from datetime import datetime, timezone
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT))

from threadpoolctl import threadpool_limits  # noqa: E402

from models.fe import Dirichlet, box_mesh, mass, stiffness  # noqa: E402
from models.fe.solvers import factorize  # noqa: E402
from tests.benchmarks.bench_fe import DAMPING, SOFT_TISSUE  # noqa: E402

METHODS = ("splu-or-inverse", "cholespy", "sized")


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=20, help="solves timed per method")
    parser.add_argument("--out", type=Path, default=ROOT / "results" / "benchmarks" / "large_solve.md")
    args = parser.parse_args()
    started = datetime.now(timezone.utc)
    mesh = box_mesh("Hex20", 20, 16, 8, size=(0.4, 0.32, 0.16))
    K, M = stiffness(mesh, SOFT_TISSUE), mass(mesh, SOFT_TISSUE)
    bc = Dirichlet.faces(mesh, mesh.face_set(lambda x: np.isclose(x[:, 2], 0.0)))
    dt = 0.1
    A = bc.reduce(M + 0.5 * dt * DAMPING.matrix(M, K) + 0.25 * dt**2 * K).tocsr()
    b = np.random.default_rng(0).normal(size=A.shape[0])
    rows = []
    with threadpool_limits(limits=1):
        for name in METHODS:
            t0 = time.perf_counter()
            f = factorize(A, name)
            t_fact = time.perf_counter() - t0
            x = f.solve(b)
            t0 = time.perf_counter()
            for _ in range(args.steps):
                f.solve(b)
            t_solve = (time.perf_counter() - t0) / args.steps
            residual = np.linalg.norm(A @ x - b) / np.linalg.norm(b)
            rows.append(f"| {name} | {type(f).__name__.lstrip('_')} | {t_fact:.1f} | {1e3 * t_solve:.1f} | {residual:.0e} |")
            print(rows[-1], flush=True)
    text = "\n".join([
        "# The large body's coarse matrix: SuperLU against cholespy", "",
        f"{started:%Y-%m-%d %H:%M} UTC, {platform.node()} ({os.cpu_count()} cores, Python {platform.python_version()}), "
        f"BLAS on one thread; `.venv/bin/python tests/benchmarks/bench_large_solve.py --steps {args.steps}`. "
        f"The effective matrix of the 20 x 16 x 8 Hex20 block (dt = 0.1 s): {A.shape[0]} free rows, {A.nnz} entries.", "",
        "| method | factorization | factor (s) | solve (ms) | residual |", "|---|---|---:|---:|---:|", *rows, "",
        "One factorization per method, so its time varies with the machine's load by tens of percent; the solve "
        f"is the mean of {args.steps}.", ""])
    args.out.write_text(text)


if __name__ == "__main__":
    main()
