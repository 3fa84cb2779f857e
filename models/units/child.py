"""One child for many regions: the fine-mesh units a child FMU runs and how it moves between them.

A child serves one region (``region_index >= 0``) or follows the parent (FOLLOW): it serves the region
the parent's active_region names, from the hand-over for it on. Each region's unit (FineUnit, CuttingUnit)
is made by ``make_unit(region)``, every one before the run (prepare = "all") or each at its first use
("on_switch"). A hand-over is taken once per version, and only for the region served; the region port's
data are pushed to the unit served, with an overlapped parent's pipelining data formed into a Pipeline
once per port version. The facades (fmus/child_facade.py) only declare variables and forward here.
"""

from models.norton import Pipeline

FOLLOW = -1  # region_index of a child that serves whichever region the parent makes active
PREPARE = ("all", "on_switch")


class RegionChild:
    """The unit(s) of a child mesh; ``unit`` is the one serving now (``serving``, its region)."""

    def __init__(self, make_unit, regions: int, region_index: int, prepare: str = "all"):
        self.make_unit, self.regions, self.region_index = make_unit, regions, region_index
        self.units = {}  # region -> its unit (one, or every region's when following)
        if prepare == "all":  # nothing assembled mid-run
            for r in (range(regions) if region_index == FOLLOW else [region_index]):
                self.units[r] = make_unit(r).prepare()
        self.serving = 0 if region_index == FOLLOW else region_index
        self.unit = self.unit_for(self.serving)
        self.taken_version = 0  # the hand-over version last taken
        self.stepped = False  # a step has been taken (before it, the parent's start region serves as it is)
        self._pipelined_by = None  # (port version, Pipeline) formed from the parent's B1 and D

    def unit_for(self, region: int):
        """The unit of ``region``: made at set-up (prepare = "all"), else now, its factors at first use."""
        if region not in self.units:
            self.units[region] = self.make_unit(region)
        return self.units[region]

    def follow(self, active_region: int, handover_version: int) -> bool:
        """Following: serve the parent's active region from its hand-over on (before the first step, the
        parent's start region as it is: both at rest). Whether the unit served changed."""
        if self.region_index != FOLLOW or not 0 <= active_region < self.regions or active_region == self.serving:
            return False
        if handover_version == self.taken_version and self.stepped:
            return False  # the hand-over for it has not come yet
        self.serving = active_region
        self.unit = self.unit_for(active_region)
        return True

    def take_over(self, active_region: int, handover_version: int, u, v, tool_force, tool_position) -> bool:
        """Start from the parent's hand-over (its state at the region's parent nodes) when it is new and
        meant for the region served. Whether it was taken."""
        if handover_version == self.taken_version or active_region != self.serving:
            return False
        k = 3 * self.unit.parent_nodes.size
        self.unit.take_over(u[:k], v[:k], tool_force.copy(), tool_position.copy())
        self.taken_version = handover_version
        return True

    def push_region(self, Z, f_eq0, f_eq1, u, t0, H, version, S, pipelining=None):
        """The region port's inputs to the unit served; ``pipelining``: (f_spec, u_free, held, B1, D) from
        an overlapped parent (padded, as the port's inputs), or None."""
        self.unit.set_region(Z, f_eq0, f_eq1, u, t0, H, version, S)
        if pipelining is None:
            return
        n = self.unit.n
        f_spec, u_free, held, B1, D = pipelining
        if self._pipelined_by is None or self._pipelined_by[0] != version:
            self._pipelined_by = (version, Pipeline(B1[:n, :n], D[:n, :n]))
        self.unit.set_pipeline(dict(spec=f_spec[:n].copy(), u_free=u_free[:n].copy(), held=held[:n].copy(),
                                    pipeline=self._pipelined_by[1], version=version))

    def state(self) -> dict:
        return {"unit": self.unit.state(), "serving": self.serving, "taken": self.taken_version}

    def restore(self, state: dict):
        self.serving, self.stepped = state["serving"], True
        self.unit = self.unit_for(self.serving)
        self.unit.restore(state["unit"])
        self.taken_version = state["taken"]
