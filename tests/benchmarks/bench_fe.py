"""FE core cost at the paper's sizes: assembly, factorization, per-step solve, by factorization.

Run:  .venv/bin/python tests/benchmarks/bench_fe.py   (or `make bench`)
Prints a table and writes results/benchmarks/fe.md. Not a test: timings depend on the machine.
"""

import argparse
import platform
import time
from pathlib import Path

import numpy as np
import scipy

from models.fe import Dirichlet, Material, RayleighDamping, box_mesh, mass, stiffness
from models.fe.solvers import METHODS, factorize

BODY = (0.10, 0.08, 0.04)  # m: the paper's block, 5 x 4 x 2 quadratic bricks of 2 cm
SOFT_TISSUE = Material(E=5.0e3, nu=0.45, rho=1000.0)
DAMPING = RayleighDamping(alpha=2.0, beta=1e-3)
CASES = [
    ("coarse 5x4x2 Hex20", "Hex20", (5, 4, 2), BODY, 1e-2),
    ("coarse 5x4x2 Hex27", "Hex27", (5, 4, 2), BODY, 1e-2),
    ("fine region 4x4x2 Hex32", "Hex32", (4, 4, 2), (0.04, 0.04, 0.02), 1e-3),
    ("fine everywhere 10x8x4 Hex32", "Hex32", (10, 8, 4), BODY, 1e-3),
    # tetrahedra: each brick of the block cut into six (models.fe.box_tet4)
    ("coarse 5x4x2 bricks of Tet10", "Tet10", (5, 4, 2), BODY, 1e-2),
    ("fine region 4x4x2 bricks of Tet10", "Tet10", (4, 4, 2), (0.04, 0.04, 0.02), 1e-3),
]


def best_of(fn, repeats):
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return min(times)


def available_methods():
    names = []
    for name in METHODS:
        try:
            factorize(__import__("scipy.sparse", fromlist=["eye"]).eye(3, format="csc"), name)
            names.append(name)
        except Exception as exc:  # a missing optional package: say so and go on
            print(f"skipping {name}: {exc}")
    return names


def measure(case, methods, steps):
    label, element, divisions, size, dt = case
    mesh = box_mesh(element, *divisions, size=size)
    t_asm = best_of(lambda: (stiffness(mesh, SOFT_TISSUE), mass(mesh, SOFT_TISSUE)), 3)
    K, M = stiffness(mesh, SOFT_TISSUE), mass(mesh, SOFT_TISSUE)
    bc = Dirichlet.faces(mesh, mesh.face_set(lambda x: np.isclose(x[:, 2], 0.0)))
    A = bc.reduce(M + 0.5 * dt * DAMPING.matrix(M, K) + 0.25 * dt**2 * K)
    b = np.random.default_rng(0).normal(size=A.shape[0])
    rows = []
    for name in methods:
        if name in ("dense-cholesky", "dense-inverse") and A.shape[0] > 5000:
            rows.append((label, bc.free.size, t_asm, name, None, None, None))
            continue
        t_fact = best_of(lambda: factorize(A, name), 3)
        f = factorize(A, name)
        x = f.solve(b)
        residual = np.linalg.norm(A @ x - b) / np.linalg.norm(b)
        t_solve = best_of(lambda: [f.solve(b) for _ in range(steps)], 3) / steps
        rows.append((label, bc.free.size, t_asm, name, t_fact, t_solve, residual))
    return rows


def machine():
    cpu = "unknown cpu"
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    return f"{platform.node()}: {cpu}, Python {platform.python_version()}, numpy {np.__version__}, scipy {scipy.__version__}"


def fmt(x, scale, digits=2):
    return "n/a" if x is None else f"{x * scale:.{digits}f}"


def table(rows):
    lines = ["| mesh | free DOFs | assembly K+M (ms) | factorization | factor (ms) | solve (ms/step) | residual |",
             "|---|---:|---:|---|---:|---:|---:|"]
    for label, ndof, t_asm, name, t_fact, t_solve, res in rows:
        lines.append(f"| {label} | {ndof} | {t_asm * 1e3:.1f} | {name} | {fmt(t_fact, 1e3, 1)} | "
                     f"{fmt(t_solve, 1e3, 3)} | {'n/a' if res is None else f'{res:.0e}'} |")
    return "\n".join(lines)


ORGAN_LINE = ("The organ-like sample (gmsh's curved Tet10, automatic regions): its mesh, assembly, factorization, "
              "set-up and per-step costs are in [organ.md](organ.md) (`tests/benchmarks/bench_organ.py`).")


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=200, help="solves per timing sample")
    parser.add_argument("--out", type=Path, default=Path("results/benchmarks/fe.md"))
    args = parser.parse_args()
    methods = available_methods()
    rows = [r for case in CASES for r in measure(case, methods, args.steps)]
    fine = [r for r in rows if r[0].startswith("fine region") and r[5] is not None]
    fastest = min(fine, key=lambda r: r[5])[3]
    text = "\n".join([
        "# FE core benchmark", "",
        f"Machine: {machine()}.", f"Command: `.venv/bin/python tests/benchmarks/bench_fe.py --steps {args.steps}`.",
        "Soft tissue E = 5 kPa, nu = 0.45, rho = 1000 kg/m^3, bottom face fixed; the factored matrix is Newmark's",
        "effective matrix M + dt/2 C + dt^2/4 K (dt = 10 ms coarse, 1 ms fine). Times are the best of 3 samples;",
        "dense Cholesky is skipped above 5000 DOFs.", "",
        table(rows), "",
        f"Fastest per-step solve on the fine region (the 1 kHz unit): **{fastest}**.", "",
        ORGAN_LINE, "",
    ])
    print(text)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(text)


if __name__ == "__main__":
    main()
