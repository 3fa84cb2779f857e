"""The Norton coupling at large rate ratios (issue 21): where it stands, per m and material.

Run:  .venv/bin/python tests/benchmarks/bench_large_m.py [--out results/benchmarks/coupling_large_m.md]

On the paper's body (tests/layered.py: 40 Hex20 parent bricks, a 32-brick Hex32 child region, 135 port
DOFs), child step h = 1 ms, parent step H = m h, for E = 5 and 30 kPa (nu 0.45, rho 1000):

- undamped, a half-sine pulse of 50 mN over 5 intervals on the child's top centre, at least 10^4 child
  steps: the largest energy after the pulse and the last, relative to the energy at the pulse's end,
  and the decay rate that is the scheme's numerical dissipation (what a user feels as damping);
- damped (Rayleigh 2 /s, 1 ms), a 2 mm smooth indentation at 2 Hz for 1 s: the RMS force error against
  the monolithic body stepped at h, beside the monolithic body stepped at H (the bar), and the wall time
  per coarse interval (a parent step and m child steps, Python driver).
"""

import argparse
import os
import platform
import sys
import time
from datetime import date
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT))

from models.coupled import CoupledBody, Load, Monolithic, TwoLevel, half_sine_pulse, smooth_indentation  # noqa: E402
from models.fe import Material, RayleighDamping  # noqa: E402
from tests.layered import CENTRE_TOP, layers  # noqa: E402

H_FINE = 1e-3
MS = (1, 2, 5, 20, 50, 100, 200)
MATERIALS = (5e3, 30e3)


def body(E, damped):
    damping = RayleighDamping(2.0, 1e-3) if damped else RayleighDamping(0.0, 0.0)
    return CoupledBody(layers(), 0, Material(E, 0.45, 1000.0), damping)


def energy_row(E, m, fine_steps=10_000):
    b = body(E, False)
    load = Load(b.surface_node_nearest(CENTRE_TOP), 2, force=half_sine_pulse(0.05, 5 * m * H_FINE))
    driver = TwoLevel(b, H_FINE, m, load)
    n = max(fine_steps // m, 6)
    energy = []
    for _ in range(n):
        driver.interval()
        energy.append(driver.energy())
    e = np.array(energy)
    seconds = (n - 5) * m * H_FINE
    decay = -np.log(e[-1] / e[4]) / seconds if e[-1] > 0 else np.inf
    return e[5:].max() / e[4], e[-1] / e[4], decay


def accuracy_row(E, m, reference, duration=1.0):
    b, load, ref = reference
    n = int(round(duration / H_FINE)) // m
    driver = TwoLevel(b, H_FINE, m, load)
    force = []
    t0 = time.perf_counter()
    for _ in range(n):
        driver.interval()
        force.append(driver.load_force())
    per = (time.perf_counter() - t0) / n
    coarse = Monolithic(b, m * H_FINE, load).run(n)["load_f"]
    r = ref[m - 1::m][:n]

    def rms(x):
        return float(np.sqrt(np.mean((np.asarray(x) - r) ** 2)) / np.sqrt(np.mean(r ** 2)))
    return rms(force), rms(coarse), per


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=ROOT / "results" / "benchmarks" / "coupling_large_m.md")
    args = parser.parse_args()
    rows = []
    for E in MATERIALS:
        b = body(E, True)
        load = Load(b.surface_node_nearest(CENTRE_TOP), 2, displacement=smooth_indentation(2e-3, frequency=2.0))
        reference = (b, load, Monolithic(b, H_FINE, load).run(1000)["load_f"])
        for m in MS:
            peak, last, decay = energy_row(E, m)
            err, bar, per = accuracy_row(E, m, reference)
            rows.append((E, m, peak, last, decay, err, bar, per))
            print(f"E {E:g} m {m}: energy {peak:.3f} / {last:.3f}, decay {decay:.2f}/s, error {err:.2e} "
                  f"(bar {bar:.2e}), {per * 1e3:.1f} ms per interval", file=sys.stderr)
    lines = ["# The Norton coupling at large rate ratios", "",
             f"{date.today()}, {platform.node()} ({os.cpu_count()} cores, Python {platform.python_version()}); "
             "`.venv/bin/python tests/benchmarks/bench_large_m.py`. The paper's body, child step 1 ms, parent "
             "step m ms; the scheme of docs/design.md (drift correction on).", "",
             "Energy: undamped, 50 mN half-sine over 5 intervals, at least 10^4 child steps; largest and last "
             "energy after the pulse over the energy at its end, and the decay rate (numerical dissipation). "
             "Error: damped, 2 mm indentation at 2 Hz for 1 s, RMS force error against the monolithic body at "
             "1 ms; the bar is the monolithic body stepped at m ms. Issue 21 asks: energy never above 1.02, "
             "error no larger than the bar.", "",
             "| E (kPa) | m | energy, largest | energy, last | decay (1/s) | error | bar | error / bar | "
             "ms per interval |", "|---:|---:|---:|---:|---:|---:|---:|---:|---:|"]
    for E, m, peak, last, decay, err, bar, per in rows:
        ratio = f"{err / bar:.1f}" if bar > 0 else "-"
        lines.append(f"| {E / 1e3:g} | {m} | {peak:.3f} | {last:.3f} | {decay:.2f} | {err:.2e} | {bar:.2e} | {ratio} | "
                     f"{per * 1e3:.1f} |")
    args.out.write_text("\n".join(lines) + "\n")
    print("\n".join(lines))


if __name__ == "__main__":
    main()
