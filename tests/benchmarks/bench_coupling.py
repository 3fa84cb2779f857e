"""Norton coupling at the paper's sizes: accuracy against the monolithic reference, and cost.

Run:  .venv/bin/python tests/benchmarks/bench_coupling.py
Prints tables and writes results/benchmarks/coupling.md. Not a test: timings depend on the machine.

Body: 40 Hex20 parent bricks (10 x 8 x 4 cm, soft tissue, bottom fixed); child region: 2 x 2 x 1 top
bricks refined into 32 Hex32. Child step h = 1 ms, parent step H = m h.
"""

import argparse
import sys
import time
from datetime import datetime, timezone
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))

from models.body import SOFT_TISSUE  # noqa: E402
from reference.harness import Load, Monolithic, TwoLevel, half_sine_pulse, smooth_indentation  # noqa: E402
from models.errors import ModelError  # noqa: E402
from models.fe import Dirichlet, box_mesh, mass, stiffness  # noqa: E402
from models.newmark import Newmark  # noqa: E402
from tests.benchmarks.bench_fe import machine  # noqa: E402
from tests.layered import CENTRE_TOP, DAMPED, coupled_body  # noqa: E402

H_FINE = 1e-3


def timed_run(driver, n_intervals):
    """Run, record load-point force and drift; return (record dict, seconds per interval)."""
    force, drift, energy = [], [], []
    t0 = time.perf_counter()
    try:
        for _ in range(n_intervals):
            driver.interval()
            force.append(driver.load_force())
            up, uc = driver.port_displacements()
            drift.append(np.abs(up - uc).max())
            energy.append(driver.energy())
    except ModelError:
        pass  # diverged: what was recorded tells
    per = (time.perf_counter() - t0) / max(len(force), 1)
    return {"load_f": np.array(force), "drift": np.array(drift), "energy": np.array(energy)}, per


def rms(x, ref):
    if len(x) < len(ref) or not np.all(np.isfinite(x)):
        return np.inf
    return float(np.sqrt(np.mean((x - ref) ** 2)) / np.sqrt(np.mean(ref**2)))


def accuracy_table(duration):
    body = coupled_body(damped=True)
    node = body.surface_node_nearest(CENTRE_TOP)
    load = Load(node, 2, displacement=smooth_indentation(2e-3, frequency=1.0))
    n_fine = int(round(duration / H_FINE))
    mono_h = Monolithic(body, H_FINE, load)
    t0 = time.perf_counter()
    reference = mono_h.run(n_fine)["load_f"]
    mono_cost = (time.perf_counter() - t0) / n_fine
    rows = []
    # (mode, m, drift gain, scheme, the mean scheme's port spring, the rest's trend beside it)
    cases = [("dynamic", m, None, "mean", True, True) for m in (1, 2, 5, 10, 20)]
    cases += [("dynamic", m, None, "mean", True, False) for m in (10, 20)]
    cases += [("dynamic", m, None, "mean", False, False) for m in (10, 20)]
    cases += [("dynamic", m, gain, "end", False, False) for m in (10, 20) for gain in (None, 0.0)]
    cases += [("static-schur", 10, None, "end", False, False), ("static-diagonal", 10, None, "end", False, False)]
    for mode, m, gain, scheme, spring, trend in cases:
        ref = reference[m - 1::m]
        kwargs = {} if gain is None else {"drift_gain": gain}
        rec, per = timed_run(TwoLevel(body, H_FINE, m, load, mode=mode, scheme=scheme, spring=spring, trend=trend,
                                      **kwargs), n_fine // m)
        coarse = Monolithic(body, m * H_FINE, load).run(n_fine // m)["load_f"] if mode == "dynamic" else None
        label = mode + (f", {scheme} force" if mode == "dynamic" else "") + (
            ((" + spring + trend" if trend else " + spring, rest flat") if spring else ", damper alone")
            if scheme == "mean" else "") + (
            "" if gain is None else ", no drift correction" if gain == 0 else f", gain {gain}")
        err = rms(rec["load_f"], ref)
        note = "" if err < 1.0 else \
            f"unstable: load force {np.abs(rec['load_f'][-1]):.1e} N after {len(rec['load_f'])} intervals"
        rows.append((label, m, err, None if coarse is None else rms(coarse, ref),
                     rec["drift"].max() if len(rec["drift"]) else np.nan, per * 1e3, note))
    return rows, mono_cost, np.abs(reference).max()


def drift_table(intervals):
    body = coupled_body(damped=False)
    node = body.surface_node_nearest(CENTRE_TOP)
    rows = []
    for m in (2, 10, 20):
        for scheme, gain in (("mean", None), ("end", 0.0), ("end", None)):
            load = Load(node, 2, force=half_sine_pulse(0.05, 5 * m * H_FINE))
            kwargs = {} if gain is None else {"drift_gain": gain}
            rec, _ = timed_run(TwoLevel(body, H_FINE, m, load, scheme=scheme, **kwargs), intervals)
            e = rec["energy"]
            label = "mean force + spring + trend (none needed)" if scheme == "mean" else "end force, " + (
                "off" if gain == 0 else "on (0.3)")
            rows.append((m, label, rec["drift"].max(), rec["drift"][-50:].max(), e[5:].max() / e[4], e[-1] / e[4]))
    return rows


def fine_everywhere_cost(steps=200):
    mesh = box_mesh("Hex32", 10, 8, 4, size=(0.10, 0.08, 0.04))
    K, M = stiffness(mesh, SOFT_TISSUE), mass(mesh, SOFT_TISSUE)
    bc = Dirichlet.faces(mesh, mesh.face_set(lambda x: np.isclose(x[:, 2], 0.0)))
    stepper = Newmark(M, DAMPED.matrix(M, K), K, H_FINE, bc=bc)
    f = np.zeros(mesh.n_dofs)
    top = mesh.node_set(lambda x: np.isclose(x[:, 2], 0.04))
    f[3 * top + 2] = -1e-4
    t0 = time.perf_counter()
    for _ in range(steps):
        stepper.step(f)
    return (time.perf_counter() - t0) / steps, bc.free.size


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--duration", type=float, default=2.0, help="simulated time of the accuracy runs, s")
    parser.add_argument("--drift-intervals", type=int, default=3000, help="coarse intervals of the drift runs")
    parser.add_argument("--out", type=Path, default=Path("results/benchmarks/coupling.md"))
    args = parser.parse_args()
    rows, mono_cost, peak = accuracy_table(args.duration)
    drift = drift_table(args.drift_intervals)
    everywhere, everywhere_dofs = fine_everywhere_cost()
    lines = [
        "# Norton coupling benchmark", "",
        f"Machine: {machine()}; run {datetime.now(timezone.utc):%Y-%m-%d %H:%M} UTC, BLAS threads as set "
        "by the environment (OMP_NUM_THREADS=1 for this file).",
        f"Command: `.venv/bin/python tests/benchmarks/bench_coupling.py --duration {args.duration} "
        f"--drift-intervals {args.drift_intervals}`.", "",
        "Paper's body: 40 Hex20 parent bricks, 10 x 8 x 4 cm, E = 5 kPa, nu = 0.45, rho = 1000 kg/m^3,",
        "Rayleigh alpha = 2 /s, beta = 1 ms, bottom fixed; child region of 2 x 2 x 1 top bricks refined into",
        "32 Hex32 (135 port DOFs). Child step h = 1 ms, parent step H = m h.", "",
        "Large rate ratios (m up to 200, E = 5 and 30 kPa, a 5,343-DOF parent beside this one; energy, numerical",
        "dissipation and cost per m): [coupling_large_m.md](coupling_large_m.md), `bench_large_m.py`.", "",
        f"## Accuracy: smooth 2 mm indentation at 1 Hz for {args.duration:g} s", "",
        f"Error: RMS of the load-point force error at the coarse points, relative to the RMS force of the",
        f"monolithic reference at step h (peak force {peak * 1e3:.1f} mN). 'monolithic at H' is the same",
        "joined system stepped at H: the bar the coupling has to clear. Cost: wall time per coarse",
        "interval (one parent step + m child steps, Python driver).", "",
        "| coupling | m | force error | monolithic at H | max interface drift (m) | ms per interval | note |",
        "|---|---:|---:|---:|---:|---:|---|",
    ]
    for label, m, err, coarse, dmax, per, note in rows:
        lines.append(f"| {label} | {m} | {err:.2e} | {'-' if coarse is None else f'{coarse:.2e}'} | "
                     f"{dmax:.1e} | {per:.2f} | {note} |")
    lines += [
        "", f"Monolithic reference (parent outside + fine region, one system) at h: {mono_cost * 1e3:.2f} ms per step.",
        f"Body at fine resolution everywhere (10 x 8 x 4 Hex32, {everywhere_dofs} free DOFs) at h: "
        f"{everywhere * 1e3:.2f} ms per step.", "",
        "Cost ratio fine-everywhere / coupled, per coarse interval (m fine steps of the whole body against",
        "one coupled interval):", "",
        "| m | fine everywhere (ms) | coupled (ms) | speedup |", "|---:|---:|---:|---:|",
    ]
    for label, m, err, coarse, dmax, per, note in rows:
        if label == "dynamic, mean force + spring + trend":
            lines.append(f"| {m} | {m * everywhere * 1e3:.2f} | {per:.2f} | {m * everywhere * 1e3 / per:.1f}x |")
    lines += [
        "", f"## Interface drift and energy: undamped, half-sine pulse of 50 mN over 5 intervals, "
            f"{args.drift_intervals} intervals", "",
        "Drift: largest difference between the provider's and the consumer's port displacements. Energy:",
        "parent + child kinetic and strain energy, relative to its value at the end of the pulse.", "",
        "| m | scheme, drift correction | max drift (m) | drift over the last 50 intervals (m) | max energy | "
        "final energy |",
        "|---:|---|---:|---:|---:|---:|",
    ]
    for m, corr, dmax, dend, emax, efinal in drift:
        lines.append(f"| {m} | {corr} | {dmax:.1e} | {dend:.1e} | {emax:.3f} | {efinal:.2e} |")
    text = "\n".join(lines) + "\n"
    print(text)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(text)


if __name__ == "__main__":
    main()
