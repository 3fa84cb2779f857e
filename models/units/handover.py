"""The state a child region starts from when it becomes active, and the force it then exerts on the parent.

Written by hand (the project's region switching). The parent's field is too coarse to hold the dent
under a pressing tool, and the parent's own bricks, fed with nodal values sampled from the old child's
fine field, are far from equilibrium: on the paper's body their elastic force on the port summed to
0.22 N under a 0.036 N press. So both sides rebuild the same thing instead:

- the child's field: the parent's values on the shared nodes; inside, the static shape under the tool's
  force at the tool's position, K_ii u_i = f_i - K_ib u_b, and the quasi-static velocity
  K_ii v_i = -K_ib v_b (interpolating the parent's velocities instead doubled the rendered force's
  step at the switch, 0.33 against 0.17 mN, the monolithic reference's own being 0.18 mN);
- the first port force the parent holds: the child's reaction lambda = -(K u + C v) at the port.

The parent's unit (which knows the child's matrices, not its state) and the child's unit compute both
from the same hand-over data, so they agree without a further exchange.
"""

import numpy as np

from models.fe.solvers import factorize


class ChildStart:
    """Builds a child's starting state from parent values; one per child system (factor kept).

    Args:
        body: the CoupledBody of the region; system: the child's System (K, C, bc; a cutting unit's
        has its cut elements removed); touch: the ToolSurface of the child mesh; method: factorization.
    """

    def __init__(self, body, system, touch, method=None):
        self.body, self.system, self.touch, self.method = body, system, touch, method
        held = np.union1d(system.bc.fixed, body.port_consumer)
        self.held = held
        self.free = np.setdiff1d(np.arange(system.K.shape[0]), held)
        self._factor = None

    def boundary(self, values) -> np.ndarray:
        """Child DOFs (interior fine nodes, then shared nodes) holding ``values`` (at the region's parent
        nodes) on the shared nodes, zero elsewhere."""
        r = self.body.region
        at_nodes = np.asarray(values, dtype=float).reshape(-1, 3)[np.searchsorted(r.parent_nodes, r.shared_nodes)]
        out = np.concatenate([np.zeros(3 * r.interior_nodes.size), at_nodes.ravel()])
        out[self.system.bc.fixed] = 0.0
        return out

    def tool_load(self, tool_force, tool_position):
        """(contact point, load on the child DOFs) of the tool's force on the body, or (None, None)."""
        force = None if tool_force is None else np.asarray(tool_force, dtype=float)
        if force is None or not np.any(force != 0) or tool_position is None:
            return None, None
        point = self.touch.point_for(tool_position)
        return point, (point.L @ self.body.consumer_prolongation).T @ force

    def prepare(self) -> "ChildStart":
        """Factor now (else at the first switch, in the middle of a run)."""
        if self._factor is None:
            K, free = self.system.K, self.free
            self._factor = factorize(K[free][:, free].tocsc(), self.method)
            self._K_fh = K[free][:, self.held]
        return self

    def state(self, u_parent, v_parent, tool_force=None, tool_position=None):
        """(u, v, contact point or None, load on the child from the tool or None)."""
        u, v = self.boundary(u_parent), self.boundary(v_parent)
        point, load = self.tool_load(tool_force, tool_position)
        free, held = self.free, self.held
        self.prepare()
        K_fh = self._K_fh
        u[free] = self._factor.solve((0.0 if load is None else load[free]) - K_fh @ u[held])
        v[free] = self._factor.solve(-(K_fh @ v[held]))
        return u, v, point, load

    def reaction(self, u, v) -> np.ndarray:
        """The force the child exerts on the parent at the port (port order), N."""
        return -(self.system.K @ u + self.system.C @ v)[self.body.port_consumer]
