"""What the child's step would cost in modal form: a measurement for a design choice (not implemented).

Run:  .venv/bin/python tests/benchmarks/bench_modal.py        (under a minute)
Prints a table and writes results/benchmarks/modal.md. BLAS on one thread; each time the fastest of 3.

The child region's Newmark step multiplies by its stiffness and by the inverse of its effective matrix,
both dense 585 x 585 (models/fe/solvers.py: _DenseSymmetric, _DenseInverse): about 2.7 MB read per step
in double precision. Every child DOF is free and its damping is Rayleigh plus the parent's impedance Z on
the port DOFs, so in the modes of (K, M) (K Phi = M Phi Lambda, Phi^T M Phi = I) the effective matrix is
diagonal plus gamma h W^T Z W, W the modes' port rows (p x n). By Woodbury a step then needs four
products with W (the port velocities, the port's force back, and the two of the low-rank correction)
and two p x p ones, instead of the two n x n products; the physical state would be formed only where it
is read (the contact point's few rows, the release rows, a field snapshot). This measures both on the
palpation's child after its first interval, checks the modal solve against the stepper's own, and times
what each form builds: the generalized eigendecomposition (once per region and material), the Woodbury
core (per parent impedance, that is at a region switch) against the dense inverse the stepper factors
there.
"""

import os
import sys
import time
from pathlib import Path

for _name in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):  # one core: BLAS too
    os.environ.setdefault(_name, "1")

import numpy as np  # noqa: E402
import scipy.linalg as la  # noqa: E402

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT))

from models.fe.solvers import factorize, symmetric_product  # noqa: E402
from tests.benchmarks.bench_fe import machine  # noqa: E402
from tests.benchmarks.bench_realtime import _per_call, unit_run  # noqa: E402

REPEATS = 3


def fastest(fn, calls=1) -> float:
    """Seconds per call of ``fn``, the fastest of REPEATS rounds of ``calls``."""
    return min(_per_call(fn, calls) for _ in range(REPEATS))


class ModalStep:
    """The products of one child step in modal form (Woodbury on the port rows), in ``dtype``."""

    def __init__(self, consumer, rayleigh, dtype=float):
        s = consumer.stepper
        M, K = s.M.toarray(), consumer.own_K.toarray()
        self.eigen_seconds = fastest(lambda: la.eigh(K, M, driver="gvd"))
        lam, self.phi = la.eigh(K, M, driver="gvd")
        alpha, beta = rayleigh
        gh = s.gamma * s.dt
        self.D = 1.0 + gh * alpha + (gh * beta + s.beta * s.dt**2) * lam  # the effective matrix without Z
        W, Z = self.phi[consumer.port], consumer.matrix

        def core():
            return np.linalg.inv(np.linalg.inv(gh * Z) + (W / self.D) @ W.T)
        self.core_seconds = fastest(core)
        self.G, self.W64 = core(), W
        self.W, self.Z, self.D_, self.G_ = (np.ascontiguousarray(x, dtype=dtype) for x in (W, Z, self.D, self.G))

    def solve(self, r_modal):
        """q'' = A_modal^-1 r (float64, the Woodbury form)."""
        W = self.W64
        y = r_modal / self.D
        return y - (W.T @ (self.G @ (W @ y))) / self.D

    def products(self, q_dot, r_diag, f_eq):
        """What a step multiplies: the port velocities W q', the port's force back W^T (Z W q' + f_eq),
        and the correction W^T G W y of the solve."""
        W, D = self.W, self.D_
        w = W @ q_dot
        y = (r_diag - W.T @ (self.Z @ w + f_eq)) / D
        return y - (W.T @ (self.G_ @ (W @ y))) / D


def products_in_a_step(s, load, steps=3000) -> tuple[float, float]:
    """(seconds per Newmark step of ``s`` under ``load``, of which in its stiffness product and its solve),
    the fastest of REPEATS rounds, the state put back before each step."""
    K, solve, clock = s._K, s._factor.solve, time.perf_counter
    spent = [0.0]

    def timed(fn):
        def call(x):
            t0 = clock()
            try:
                return fn(x)
            finally:
                spent[0] += clock() - t0
        return call

    state = (s.u, s.v, s.a, s.steps)
    s._K, s._factor.solve = timed(K), timed(solve)
    best = (float("inf"), 0.0)
    try:
        for _ in range(REPEATS):
            spent[0], t0 = 0.0, clock()
            for _ in range(steps):
                s.u, s.v, s.a, s.steps = state
                s.step(load)
            best = min(best, ((clock() - t0) / steps, spent[0] / steps))
    finally:
        s._K = K
        del s._factor.solve  # the instance's wrapper: the class's method again
        s.u, s.v, s.a, s.steps = state
    return best


def main():
    _, _, _, (_, fines, _) = unit_run(1000.0, 0.05, method=None)  # the child built and factored, as at a switch
    fine = fines[0]
    consumer, s = fine.consumer, fine.consumer.stepper
    n, p = s.n_dofs, consumer.port.size
    assert not s.bc.fixed.size, "the modal form here assumes a child with every DOF free"
    modal = ModalStep(consumer, fine.consumer_system().rayleigh)
    modal32 = ModalStep(consumer, fine.consumer_system().rayleigh, np.float32)

    # the modal solve against the stepper's own factor (the effective matrix with Z inside)
    r = np.random.default_rng(0).standard_normal(n)
    a_stepper = s._factor.solve(r)
    a_modal = modal.phi @ modal.solve(modal.phi.T @ r)
    difference = np.linalg.norm(a_modal - a_stepper) / np.linalg.norm(a_stepper)

    x = np.random.default_rng(1).standard_normal(n)
    f_eq = np.random.default_rng(2).standard_normal(p)
    K_single, A_single = symmetric_product(s.K, "single"), factorize(s.effective, None, "single")
    current = fastest(lambda: (s._K(x), s._factor.solve(x)), 3000)
    current32 = fastest(lambda: (K_single(x), A_single.solve(x)), 3000)
    modal_products = fastest(lambda: modal.products(x, x, f_eq), 3000)
    x32, f32 = x.astype(np.float32), f_eq.astype(np.float32)
    modal_products32 = fastest(lambda: modal32.products(x32, x32, f32), 3000)
    dense_inverse = fastest(lambda: factorize(s.effective, None))
    step, in_step = products_in_a_step(s, consumer.load(0.5))

    lines = ["# The child's step in modal form (a measurement, not implemented)", "",
             f"Machine: {machine()}.", "Command: `.venv/bin/python tests/benchmarks/bench_modal.py`.", "",
             f"The palpation's child after its first interval: {n} DOFs, all free, port of {p} DOFs. Products",
             "of one step only (the O(n) vector updates of either form left out); fastest of 3 rounds of 3000.",
             "The modal form's W, Z and G in the given precision; the eigendecomposition and the Woodbury core",
             "in double. Built at a switch: what the stepper factors with a new parent impedance.", "",
             "| form | products per step: double / single (us) | built at a switch (ms) | built once per region (ms) |",
             "|---|---:|---:|---:|",
             f"| now: stiffness and inverse, dense {n} x {n} | {1e6 * current:.1f} / {1e6 * current32:.1f} | "
             f"dense inverse: {1e3 * dense_inverse:.1f} | - |",
             f"| modal: four products with W ({p} x {n}), two {p} x {p} | {1e6 * modal_products:.1f} / "
             f"{1e6 * modal_products32:.1f} | Woodbury core: {1e3 * modal.core_seconds:.1f} | "
             f"eigendecomposition: {1e3 * modal.eigen_seconds:.1f} |", "",
             f"Inside the stepper's own step (double, warm, its state put back each time) the same two products take "
             f"{1e6 * in_step:.1f} us of the step's {1e6 * step:.1f} us: the two matrices do not stay in the cache together.",
             f"The modal solve against the stepper's own factor: relative difference {difference:.1e}.",
             f"At 1 kHz the modal form would save {1e3 * (current - modal_products):.3f} s per simulated second in "
             f"double and {1e3 * (current32 - modal_products32):.3f} s in single precision."]
    print("\n".join(lines))
    out = ROOT / "results" / "benchmarks" / "modal.md"
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text("\n".join(lines) + "\n")
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
