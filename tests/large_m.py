"""The coupling at large rate ratios (issue 21), measured the same way by its tests and its benchmark.

Bodies: the paper's (tests/layered.py: 40 Hex20 parent bricks, 891 parent DOFs) and a larger parent
(models/bodies/medium.toml: 10 x 8 x 4 Hex20 bricks, 5,343 parent DOFs), each with a 32-brick Hex32
child region and 135 port DOFs, nu 0.45, rho 1000, child step h = 1 ms, parent step H = m h.

- ``energy_run``: undamped, a half-sine pulse of 50 mN over 5 intervals on the child's top centre, then
  free; the energy at every coarse point after the pulse over the energy at its end.
- ``force_errors``: damped (Rayleigh 2 /s, 1 ms), a 2 mm smooth indentation at 2 Hz for 1 s; the RMS
  force error against the monolithic body at h, and the bar: the monolithic body stepped at H.
"""

from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path

import numpy as np

from models.coupled import CoupledBody
from reference.harness import Load, Monolithic, TwoLevel, half_sine_pulse, smooth_indentation
from models.fe import Material, RayleighDamping
from tests.layered import CENTRE_TOP, layers

H_FINE = 1e-3  # s
MS = (1, 2, 5, 20, 50, 100, 200)
MATERIALS = (5e3, 30e3)  # Pa: the paper's soft tissue, and a stiffer one
PULSE_INTERVALS = 5
MEDIUM = Path(__file__).resolve().parents[1] / "models" / "bodies" / "medium.toml"
TOPS = {"paper": CENTRE_TOP, "medium": (0.10, 0.08, 0.08)}  # m: the middle of region 0's top face


@lru_cache(maxsize=None)
def _layers(name):
    if name == "paper":
        return layers()
    from fmus.build import load_config
    from models.bodyconfig import BodyConfig
    return BodyConfig.from_dict(load_config(MEDIUM)).layers()


@lru_cache(maxsize=None)
def body(name: str, E: float, damped: bool) -> CoupledBody:
    damping = RayleighDamping(2.0, 1e-3) if damped else RayleighDamping(0.0, 0.0)
    return CoupledBody(_layers(name), 0, Material(E, 0.45, 1000.0), damping)


def top_node(b: CoupledBody, name: str) -> int:
    return b.surface_node_nearest(TOPS[name])


@dataclass
class EnergyRun:
    relative: np.ndarray  # energy at each coarse point after the pulse over the energy at its end
    seconds: float  # simulated time after the pulse
    jumps: int  # intervals whose consumer started its equivalent force with a jump (mean scheme)

    @property
    def largest(self) -> float:
        return float(self.relative.max())

    @property
    def last(self) -> float:
        return float(self.relative[-1])

    @property
    def decay(self) -> float:
        """Decay rate of the energy after the pulse, 1/s: the scheme's numerical dissipation."""
        return float(-np.log(self.relative[-1]) / self.seconds) if self.relative[-1] > 0 else np.inf


def energy_run(name: str, E: float, m: int, fine_steps: int = 10_000, scheme: str = "mean",
               spring: bool = True, trend: bool = True) -> EnergyRun:
    b = body(name, E, False)
    load = Load(top_node(b, name), 2, force=half_sine_pulse(0.05, PULSE_INTERVALS * m * H_FINE))
    driver = TwoLevel(b, H_FINE, m, load, scheme=scheme, spring=spring, trend=trend)
    n = max(-(-fine_steps // m), PULSE_INTERVALS + 1)
    energy = np.empty(n)
    for i in range(n):
        driver.interval()
        energy[i] = driver.energy()
    end_of_pulse = energy[PULSE_INTERVALS - 1]
    return EnergyRun(energy[PULSE_INTERVALS:] / end_of_pulse, (n - PULSE_INTERVALS) * m * H_FINE,
                     driver.consumer.jumps)


@lru_cache(maxsize=None)
def _indentation(name: str, E: float):
    b = body(name, E, True)
    load = Load(top_node(b, name), 2, displacement=smooth_indentation(2e-3, frequency=2.0))
    return b, load, Monolithic(b, H_FINE, load).run(1000)["load_f"]


@lru_cache(maxsize=None)
def force_errors(name: str, E: float, m: int, scheme: str = "mean", clock=None,
                 spring: bool = True, trend: bool = True) -> tuple[float, float, float]:
    """(coupled error, bar, seconds per coarse interval): RMS force errors over 1 s against the monolithic
    body at h, relative to the reference's RMS; ``clock`` (a time.perf_counter) times the coupled run.
    ``spring``: the mean scheme's port spring (False: the damper alone); ``trend``: the
    rest of the equivalent force beside it on the line of its change (False: flat)."""
    b, load, reference = _indentation(name, E)
    n = 1000 // m
    driver = TwoLevel(b, H_FINE, m, load, scheme=scheme, spring=spring, trend=trend)
    force = np.empty(n)
    start = clock() if clock else 0.0
    for i in range(n):
        driver.interval()
        force[i] = driver.load_force()
    per_interval = (clock() - start) / n if clock else 0.0
    coarse = Monolithic(b, m * H_FINE, load).run(n)["load_f"]
    r = reference[m - 1::m][:n]

    def rms(x):
        return float(np.sqrt(np.mean((x - r) ** 2)) / np.sqrt(np.mean(r**2)))
    return rms(force), rms(coarse), per_interval
