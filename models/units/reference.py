"""The monolithic reference for a tool on the body: one system, stepped at the fine step.

The body is refined wherever the tool may go (one child region covering every region of the
co-simulation) and parent and child are solved together (CoupledBody.monolithic), so no port, no
coarse step and no switch stand between the tool and the body. It offers the same tool port as the
fine mesh unit, so the device runs against either; tests compare the co-simulated rendered force with it.
"""

import numpy as np

from models.bodyconfig import BodyConfig
from models.coupled import CoupledBody
from models.units.contact import ToolPort, region_surface


def covering(config: BodyConfig) -> BodyConfig:
    """``config`` with its regions replaced by one region covering all of them (their bounding patch)."""
    origins = np.array(config.region_origins)
    lo, hi = origins.min(0), origins.max(0) + np.array(config.patch)
    return BodyConfig(**{**config.__dict__, "patch": tuple(int(x) for x in hi - lo),
                         "region_origins": (tuple(int(x) for x in lo),)})


class ReferenceBody:
    """The body of ``layers`` (one region: the refined part) under a tool, one Newmark step of ``h`` per call."""

    def __init__(self, layers, material, damping, h: float, method=None):
        self.body = CoupledBody(layers, 0, material, damping)
        self.h = h
        self.stepper = self.body.monolithic.stepper(h, method)
        self.tool = ToolPort(self.body.monolithic_prolongation, region_surface(self.body.region))
        self._no_load = np.zeros(self.stepper.n_dofs)

    def tool_outputs(self, tool_position, t: float) -> dict:
        return self.tool.outputs(self.stepper, tool_position, t, self.h, lambda: self._no_load)

    def step(self, t: float, tool_position, tool_force):
        self.tool_outputs(tool_position, t)
        self.tool.complete(tool_force)

    def energy(self) -> float:
        return sum(self.stepper.energy())

    def fine_displacement(self) -> np.ndarray:
        return self.body.monolithic_prolongation @ self.stepper.u
