"""The whole parent mesh under the tool: what renders contact where no child region is.

When the tool is over no child region, no child is active and the coarse unit steps the whole parent
(no region removed) at its own step H, offering the tool port itself at the point of its surface under
the tool tip, exactly as a child does at its fine step (models.units.contact.ToolPort).
"""

import numpy as np
import scipy.sparse as sp

from models.coupled import System, node_dofs, parent_matrices
from models.fe import Dirichlet
from models.units.contact import ToolPort, ToolSurface


class WholeBody:
    """The parent of ``layers`` with every element, fixed faces fixed, stepped at ``H`` (s), and its tool port.

    ``tool_outputs(position, t)`` takes the free step of [t, t + H] on first call; ``complete(force)``
    ends it with the tool's force on the body (3,) at t + H. ``start(u, v, tool_force, tool_position)``
    sets the state from the coarse unit's bookkeeping of every parent node (n_dofs,).
    """

    def __init__(self, layers, material, damping, H: float, method=None):
        parent = layers.parent
        K, M = parent_matrices(parent, material)  # shared with the regions' providers (models.coupled)
        fixed_nodes = layers.parent_fixed_nodes()
        self.system = System(M, damping.matrix(M, K), K, Dirichlet(parent.n_dofs, node_dofs(fixed_nodes)),
                             rayleigh=(damping.alpha, damping.beta))
        self.stepper = self.system.stepper(H, method)
        self.H = H
        free_nodes = np.setdiff1d(np.arange(parent.n_nodes), fixed_nodes)
        touch = ToolSurface(parent, parent.boundary_faces(), free_nodes, fixed_nodes)
        self.tool = ToolPort(sp.identity(parent.n_dofs, format="csr"), touch)
        self._no_load = np.zeros(parent.n_dofs)

    def prepare(self) -> "WholeBody":
        """Factor now (else at the first time the tool leaves every region, mid-run)."""
        self.stepper.prepare()
        return self

    def start(self, u, v, tool_force=None, tool_position=None):
        """Take the state ``u``, ``v`` (every parent DOF); with the tool's force (3,) on the body at
        ``tool_position``, the tool port starts there holding it. A new tool port version either way: the
        device was fed by another unit's port until now."""
        s = self.stepper
        f = np.zeros(s.n_dofs)
        if tool_position is not None and np.all(np.isfinite(tool_position)):
            force = np.zeros(3) if tool_force is None else np.asarray(tool_force, dtype=float)
            point = self.tool.touch.point_for(tool_position)
            self.tool.pending = None
            self.tool.attach(s, point, force)
            f = (point.L.T @ force) if np.any(force) else f
        s.initialize(np.asarray(u, dtype=float), np.asarray(v, dtype=float), f)
        self.tool.pending = None
        self.tool.version += 1

    def tool_outputs(self, tool_position, t: float) -> dict:
        return self.tool.outputs(self.stepper, tool_position, t, self.H, lambda: self._no_load)

    def complete(self, tool_position, t: float, tool_force, tool_f_eq=None):
        """End [t, t + H] with the tool's force on the body at its end (solved against ``tool_f_eq``)."""
        self.tool_outputs(tool_position, t)
        self.tool.complete(tool_force, tool_f_eq)

    def now(self) -> tuple[np.ndarray, np.ndarray]:
        """(u, v) at the body's time, also while the next free step is pending."""
        if self.tool.pending is not None:
            return self.tool.committed()
        return self.stepper.u, self.stepper.v

    def energy(self) -> float:
        u, v = self.now()
        K, M = self.system.K, self.system.M
        return 0.5 * float(v @ (M @ v)) + 0.5 * float(u @ (K @ u))

    def state(self) -> dict:
        s = self.stepper
        return dict(stepper=(s.u.copy(), s.v.copy(), s.a.copy(), s.steps), tool=self.tool.state())

    def restore(self, state: dict):
        s = self.stepper
        s.u, s.v, s.a = (np.copy(x) for x in state["stepper"][:3])
        s.steps = state["stepper"][3]
        if state["tool"]["contact"] is not None:
            self.tool.restore(state["tool"], s)
