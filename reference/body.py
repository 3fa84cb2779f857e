"""The monolithic reference for a tool on the body: one system, stepped at the fine step.

The body is refined wherever the tool may go (one child region covering every region of the
co-simulation) and parent and child are solved together (CoupledBody.monolithic), so no port, no
coarse step and no switch stand between the tool and the body. It offers the same tool port as the
fine mesh unit, so the device runs against either; tests compare the co-simulated rendered force with it.
"""

from dataclasses import replace

import numpy as np
import scipy.sparse as sp

from models.bodyconfig import BodyConfig
from models.coupled import CoupledBody, node_dofs
from models.units.contact import ToolPort, ToolSurface, region_surface


def covering(config: BodyConfig) -> BodyConfig:
    """``config`` with its regions replaced by one region covering all of them: their bounding patch
    on a block, their union on a body from a mesh file."""
    if config.cells:
        union = np.unique(np.concatenate([r.elements for r in config.layers().regions]))
        return replace(config, region_boxes=(), region_sets=(), regions="", region_cells=(tuple(union.tolist()),))
    origins = np.array(config.region_origins)
    lo, hi = origins.min(0), origins.max(0) + np.array(config.patch)
    return replace(config, patch=tuple(int(x) for x in hi - lo), region_origins=(tuple(int(x) for x in lo),))


class ReferenceBody:
    """The body of ``layers`` (one region: the refined part) under a tool, one Newmark step of ``h`` per call.

    ``surface``: where the tool touches, "region" (the refined part's surface) or "outside" (the
    parent's surface outside it, for a tool pressing where the co-simulation has no child)."""

    def __init__(self, layers, material, damping, h: float, method=None, surface: str = "region"):
        self.body = CoupledBody(layers, 0, material, damping)
        self.h = h
        self.stepper = self.body.monolithic.stepper(h, method)
        if surface == "region":
            self.tool = ToolPort(self.body.monolithic_prolongation, region_surface(self.body.region))
        else:
            self.tool = ToolPort(*self._outside_surface(layers))
        self._no_load = np.zeros(self.stepper.n_dofs)

    def _outside_surface(self, layers):
        """(parent DOFs from the system's DOFs, the parent's touchable surface outside the region): the
        system's first DOFs are the parent's outside nodes (CoupledBody.monolithic)."""
        r, parent = self.body.region, layers.parent
        rows = node_dofs(r.outside_nodes)
        P = sp.csr_matrix((np.ones(rows.size), (rows, np.arange(rows.size))), shape=(parent.n_dofs, self.stepper.n_dofs))
        outside_elements = np.setdiff1d(np.arange(parent.n_elements), r.elements)
        fixed = layers.parent_fixed_nodes()
        touch = ToolSurface(parent, parent.boundary_faces(outside_elements), np.setdiff1d(r.outside_nodes, fixed),
                            np.union1d(r.shared_nodes, fixed))
        return P, touch

    def tool_outputs(self, tool_position, t: float) -> dict:
        return self.tool.outputs(self.stepper, tool_position, t, self.h, lambda: self._no_load)

    def step(self, t: float, tool_position, tool_force):
        self.tool_outputs(tool_position, t)
        self.tool.complete(tool_force)

    def energy(self) -> float:
        return sum(self.stepper.energy())

    def fine_displacement(self) -> np.ndarray:
        return self.body.monolithic_prolongation @ self.stepper.u
