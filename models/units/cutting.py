"""The cutting unit: a fine mesh whose blade removes the elements it presses through.

Same ports as the fine mesh unit, so it takes its place in a system. The blade is the tool tip: when the
force it presses with exceeds ``cut_force``, the intact elements around the contact node are removed
(at most one cut per step). The unit then rebuilds its matrices, its effective matrix with the parent's
impedance, and its tool port at the new surface; the shared nodes stay, so the parent's port stays valid.
"""

import numpy as np

from models.errors import ModelError
from models.units.fine import FineUnit


class CuttingUnit(FineUnit):
    """FineUnit plus a blade. ``cut_force`` in N."""

    def __init__(self, *args, cut_force: float = 0.02, **kwargs):
        super().__init__(*args, **kwargs)
        if not cut_force > 0:
            raise ModelError(f"cut_force must be positive, got {cut_force}")
        self.cut_force = float(cut_force)
        self.removed = np.zeros(self.body.region.mesh.n_elements, dtype=bool)

    def consumer_system(self):
        return self.body.consumer_without(np.flatnonzero(self.removed))

    def step(self, t, tool_position, tool_force, tool_f_eq=None):
        super().step(t, tool_position, tool_force, tool_f_eq)
        if np.linalg.norm(tool_force) > self.cut_force:
            self._cut(self.contact_node)

    def _cut(self, node):
        mesh = self.body.region.mesh
        around = np.flatnonzero(np.any(mesh.cells == node, axis=1) & ~self.removed)
        if not around.size or around.size == np.count_nonzero(~self.removed):
            return  # nothing left to cut here, or the cut would remove the whole region
        self.removed[around] = True
        self._set_surface(mesh.boundary_faces(np.flatnonzero(~self.removed)))
        self._built_version = None  # rebuild matrices and ports now, at the new surface
        self.tool.contact = self.contact_point_for(mesh.nodes[node])
        self._ensure_consumer()

    @property
    def cut_count(self) -> int:
        return int(self.removed.sum())

    def state(self) -> dict:
        return super().state() | {"removed": self.removed.copy()}

    def restore(self, state: dict):
        if not np.array_equal(state["removed"], self.removed):
            self.removed = state["removed"].copy()
            self._set_surface(self.body.region.mesh.boundary_faces(np.flatnonzero(~self.removed)))
            self._built_version = None
        super().restore(state)
