"""The facade shared by the child-mesh FMUs (FineMesh, Cutting): consumer of `region`, provider of `tool`.

Travels inside those FMUs as resources/fmus/child_facade.py; joined with fmus/fmi2.py's or fmus/fmi3.py's
base by the build.
"""

import numpy as np

import ports

from fmus.facade import (INPUT, OUTPUT, PARAMETER, STEP, TOOL_OUTPUTS, DerivedOutputs, Initialization, Integer,
                         body_material, body_parameters, body_problems, check_step, guarded, read_config,
                         tool_values_of)
from models.bodyconfig import BodyConfig
from models.units.child import FOLLOW, RegionChild
from models.units.contact import DeviceWatch
from models.units.fine import CHILD_DISSIPATION


class ChildMesh(DerivedOutputs, Initialization):
    """A child region's fine mesh (parameter region_index): what FineMesh and Cutting share.

    ``region_index = -1`` (FOLLOW): one instance serves every region, the one the parent's
    active_region names, switching at each hand-over (a body whose regions were picked automatically
    has tens of them: one unit in the description instead of one per region). Every region's unit is
    built at set-up (prepare = "all"), so a switch assembles nothing; with prepare = "on_switch" each
    region's at its first switch.

    Subclasses name the unit (``make_unit``) and may add variables (``more_variables``) and outputs
    refreshed after each step (``publish_more``).
    """

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        config = read_config(self.resources)
        self.config = BodyConfig.from_dict(config)
        w = self.width = config["width"]
        self.rZ = np.zeros((w, w))
        self.r_f_eq0, self.r_f_eq1, self.r_u = (np.zeros(w) for _ in range(3))
        self.r_t0, self.r_H, self.r_version, self.r_n = 0.0, 0.0, 0, 0
        # tool.position, tool.f, tool.f_eq (PortVariables.fields)
        self.tool_in = np.array([0.04, 0.04, 0.05] + [0.0] * 6)
        self.time, self.contact_node = 0.0, 0
        self.n_handover = 3 * config["region_nodes"]
        self.n_field = 3 * config["fine_nodes"]
        self.handover_u, self.handover_v = np.zeros(self.n_handover), np.zeros(self.n_handover)
        self.handover_version = 0
        self.active_region = 0
        self.release_region = -1
        self.child = None  # the units and the region served (models.units.child.RegionChild), made at set-up
        self._tool = None
        self._watch = DeviceWatch()  # what the device's inputs show of a broken port rule, said once each
        v = self.Ports(self)
        self.regions = self.config.n_regions
        body_parameters(v, self, 1e-3, "which child region this mesh refines (-1: any, the parent's active one)",
                        self.regions, lowest=FOLLOW)
        self.precision = "double"
        self.numerical_damping = CHILD_DISSIPATION
        v.scalar("numerical_damping", self, "numerical_damping", PARAMETER, low=0.0, high=0.49,
                 description="d of the child's Newmark scheme (gamma = 1/2 + d): damps what a hand-over or a "
                 "cut excites at period 2 steps; 0 is average acceleration")
        v.text("precision", self, "precision", description="double | single: the precision of the step's dense "
               "products (single: about 1e-7 of each, faster)")
        pipelining = self._declare_region_port(v, w)
        tool = v.fields(self, "tool_in", [("tool.position", (3,), "tool tip, m"),
                                          ("tool.f", (3,), "force of the tool on the body, N"),
                                          ("tool.f_eq", (3,),
                                           "(optional) the equivalent force tool.f was solved against, N")],
                         INPUT)
        self.tool_position, self.tool_force, self.tool_f_eq = tool["tool.position"], tool["tool.f"], tool["tool.f_eq"]
        feed = [ports.region(n) for n in ports.REGION_FEED] + pipelining
        feed += ["tool.position"]
        feed += ["handover.version", "active_region", "handover.u", "handover.v"]
        self._tool_idle = {"Z": np.zeros((3, 3)), **{k: np.zeros(3) for k in ports.TOOL_VECTORS}, "t0": 0.0, "H": 0.0,
                           "version": 0}
        self._tool_flat = None  # (the tool outputs, tool_values of them), made on first read
        # in the order of the device's inputs (Z, f_eq0, f_eq1, t0, H, x, normal, v), then u: what moves
        # every step (all but Z, which moves with the version) is one slice
        v.fields(self, "tool_values", TOOL_OUTPUTS, OUTPUT, depends_on=feed)
        v.scalar("tool.version", self, "tool_version", OUTPUT, kind=Integer, depends_on=feed,
                 description="changes whenever tool.Z changes")
        v.vector("handover.u", self, "handover_u", self.n_handover, INPUT, description="parent state to start from, m")
        v.vector("handover.v", self, "handover_v", self.n_handover, INPUT, description="same, velocities, m/s")
        v.scalar("handover.version", self, "handover_version", INPUT, kind=Integer)
        v.scalar("active_region", self, "active_region", INPUT, kind=Integer,
                 description="the parent's active region: a hand-over is taken only when it is this one")
        v.vector("release.u", self, "release_u", self.n_handover, OUTPUT, description="state at the parent nodes, m")
        v.vector("release.v", self, "release_v", self.n_handover, OUTPUT, description="same, velocities, m/s")
        v.scalar("release.region", self, "release_region", OUTPUT, kind=Integer)
        v.scalar("contact_node", self, "contact_node", OUTPUT, kind=Integer)
        v.vector("field.u", self, "field", self.n_field, OUTPUT,
                 description="displacement of every fine node (node-major x, y, z; read at a visual rate), m")
        v.scalar("energy", self, "energy", OUTPUT, description="kinetic + strain energy, J")
        self.more_variables(v)
        v.problems_output(self.check_parameters)
        self.ports = v
        self._interval_inputs = v.references([n for n in feed if not n.startswith("tool.")])

    def _declare_region_port(self, v, w) -> list[str]:
        """The region port's variables (the consumer's side, padded to the width ``w``), with the pipelining
        data an overlapped parent gives; returns the names of those (empty in the FMI 2 build)."""
        v.matrix("region.Z", self, "rZ", w, w, INPUT)
        self.rS = np.zeros((w, w))
        v.matrix("region.S", self, "rS", w, w, INPUT, description="(optional) the parent's port spring, its static "
                 "stiffness at the port, N/m; zeros: the child sees the damper Z alone")
        v.vector(ports.region(ports.F_EQ0), self, "r_f_eq0", w, INPUT)
        v.vector(ports.region(ports.F_EQ1), self, "r_f_eq1", w, INPUT)
        v.vector("region.u", self, "r_u", w, INPUT,
                 description="parent's port displacement at t0 (monitoring: the coupling keeps the sides equal)")
        v.scalar("region.t0", self, "r_t0", INPUT, description="start of the interval the data hold for, s")
        v.scalar("region.H", self, "r_H", INPUT, description="length of that interval, s")
        v.scalar("region.version", self, "r_version", INPUT, kind=Integer, description="changes whenever Z changes")
        v.scalar("region.n", self, "r_n", INPUT, kind=Integer, description="live port DOFs (the rest is padding)")
        v.vector("region.f", self, "f_out", w, OUTPUT,
                 description="port force on the parent, its mean over the interval, N")
        pipelining = []
        if v.ARRAYS:  # optional: given by an overlapped parent, whose data then come one interval late
            self.p_f_spec, self.p_u_free, self.p_held = (np.zeros(w) for _ in range(3))
            self.p_B1, self.p_D = np.zeros((w, w)), np.zeros((w, w))
            v.vector("region.f_spec", self, "p_f_spec", w, INPUT,
                     description="(optional) the parent's next equivalent force from its speculative step, N")
            v.vector("region.u_free", self, "p_u_free", w, INPUT, description="(optional) its free port "
                     "displacement at t0 + H, m")
            v.vector("region.held", self, "p_held", w, INPUT, description="(optional) the port force it held, N")
            v.matrix("region.B1", self, "p_B1", w, w, INPUT, description="(optional) change of its next equivalent "
                     "force per change of the port force")
            v.matrix("region.D", self, "p_D", w, w, INPUT, description="(optional) change of its port displacement "
                     "per change of the port force, m/N")
            pipelining = [ports.region(n) for n in ports.PIPELINED]
        return pipelining

    def more_variables(self, ports):
        """Extra parameters and outputs of a subclass."""

    def check_parameters(self) -> list[str]:
        """What is wrong with the parameters as set (a subclass adds its own), found without building."""
        problems = body_problems(self, self.regions, lowest=FOLLOW)
        if self.precision not in ("double", "single"):
            problems.append(f"precision must be 'double' or 'single', got {self.precision!r}")
        if not 0 <= self.numerical_damping < 0.5:
            problems.append(f"numerical_damping must lie in [0, 0.5), got {self.numerical_damping}")
        return problems

    def make_unit(self, layers, material, damping, region: int):
        raise NotImplementedError

    def publish_more(self):
        """Refresh a subclass's own outputs after a step."""

    def _build(self):
        made = (self.config.layers(), *body_material(self))
        self.child = RegionChild(lambda region: self.make_unit(*made, region), self.regions, self.region_index,
                                 self.prepare)

    @property
    def unit(self):
        """The unit serving now (None before set-up)."""
        return None if self.child is None else self.child.unit

    @unit.setter
    def unit(self, value):  # (Initialization: None when a build failed, so the next one starts afresh)
        if value is not None:
            raise ValueError("a child's unit is the one its RegionChild serves")
        self.child = None

    @property
    def serving(self):
        return None if self.child is None else self.child.serving

    def _tool_out(self) -> dict:
        """Tool port data for [time, time + h]: the free step runs on first read (direct feedthrough)."""
        if self.unit is None or self._initializing:  # the free step waits for the first step's inputs
            return self._tool_idle
        if self._tool is None:
            if self.time < self.r_t0:  # active again (or for the first time) at the parent's coarse point:
                self.time = self.r_t0  # its outputs, read before its first step there, start at that point
            self._follow()
            self._push_region()
            self._maybe_take_over()
            result = guarded(self, "tool outputs", self.unit.tool_outputs, self.tool_position, self.time)
            if result is False:  # logged; the next step reports the failure
                return self._tool_idle
            self._tool = result
        return self._tool

    @property
    def tool_values(self) -> list:
        """The tool outputs as registered (Z row-major, f_eq0, f_eq1, t0, H, x, normal, v, u): floats, once per
        interval."""
        tool = self._tool_out()
        if self._tool_flat is None or self._tool_flat[0] is not tool:
            self._tool_flat = (tool, tool_values_of(tool))
        return self._tool_flat[1]

    def inputs_changed(self, vrs):
        """Inputs were set: tool outputs computed from older region data no longer hold (a master that
        reads every output after a step, as libcosim's observers do, reads them before it sets the next
        step's region data). The tool's own inputs are not among them: the contact point of an interval
        is chosen at its start, and tool.f and a later tool.position complete the step (fast-first)."""
        if self._tool is not None and not self._interval_inputs.isdisjoint(vrs):
            self._tool = None
            self.unit.discard_tool_outputs()

    def _follow(self):
        if self.child.follow(self.active_region, self.handover_version):
            self.forget_outputs()

    def _maybe_take_over(self):
        if self.child.take_over(self.active_region, self.handover_version, self.handover_u, self.handover_v,
                                self.tool_force, self.tool_position):
            self.forget_outputs()

    def _push_region(self):
        pipelined = getattr(self, "p_f_spec", None) is not None and self.ports.was_set(ports.region(ports.F_SPEC))
        self.child.push_region(self.rZ, self.r_f_eq0, self.r_f_eq1, self.r_u, self.r_t0, self.r_H, self.r_version,
                               self.rS, (self.p_f_spec, self.p_u_free, self.p_held, self.p_B1, self.p_D)
                               if pipelined else None)

    def do_step(self, current_time, step_size):
        return self.step_result(guarded(self, STEP, self._step, current_time, step_size), current_time + step_size)

    def _step(self, t, h):
        check_step(h, self.step_size)
        self.time = t
        tool = self._tool_out()
        if tool is not self._tool_idle:
            for message in self._watch.see(t, h, self.tool_force, self.tool_position, tool[ports.NORMAL]):
                self.log_warning(message)
        f_eq = self.tool_f_eq if self.ports.was_set("tool.f_eq") else None  # optional: a consumer may not give it
        self.unit.step(t, self.tool_position, self.tool_force, f_eq)
        self._tool = None
        self.time = t + h
        self.contact_node = int(self.unit.contact_node or 0)
        self.release_region = self.serving
        self.child.stepped = True
        self.forget_outputs()
        self.publish_more()
        return True

    def _energy(self):
        return {"energy": 0.0 if self.unit is None else self.unit.energy()}

    def _field(self):
        field = np.zeros(self.n_field)
        if self.unit is not None:  # the unit reports its state at its time, also while a free step is pending
            u_fine = self.unit.fine_displacement()
            field[: u_fine.size] = u_fine
        return {"field": field}

    def _release(self):
        u, v = np.zeros(self.n_handover), np.zeros(self.n_handover)
        if self.unit is not None:
            ru, rv = self.unit.release()
            u[: ru.size], v[: rv.size] = ru, rv
        return {"release_u": u, "release_v": v}

    def _region_force(self):
        return {"f_out": np.zeros(self.width) if self.unit is None else self.unit.region_force()}

    # region.f: read by the parent once per coarse interval, so computed then, not at every fine step
    f_out = property(lambda self: self.derived("f_out", self._region_force))
    release_u = property(lambda self: self.derived("release_u", self._release))
    release_v = property(lambda self: self.derived("release_v", self._release))
    field = property(lambda self: self.derived("field", self._field))
    energy = property(lambda self: self.derived("energy", self._energy))

    def _get_fmu_state(self):
        return {"child": self.child.state(), "time": self.time, "tool": self._tool,
                "arrays": [a.copy() for a in (self.tool_force, self.tool_position, self.tool_f_eq)]}

    def _set_fmu_state(self, state):
        self.child.restore(state["child"])
        self.time, self._tool = state["time"], state["tool"]
        for a, b in zip((self.tool_force, self.tool_position, self.tool_f_eq), state["arrays"]):
            a[:] = b
        self.forget_outputs()


# The tool port's version, read through the free step of the coming interval (ChildMesh._tool_out).
ChildMesh.tool_version = property(lambda self: int(self._tool_out()["version"]))
