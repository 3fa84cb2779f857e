"""CoarseMesh: provider of the `region` port (thin facade over models.units.coarse).

FMI-version free: fmus/build.py joins it with fmus/fmi3.py's base (the default) or fmus/fmi2.py's.
"""

import numpy as np

import ports

from fmus.facade import (CALCULATED, FMU_FACTORIZATION, INPUT, OUTPUT, PARAMETER, STEP, TOOL_OUTPUTS, TOOL_SIZE,
                         DerivedOutputs, Initialization, Integer, body_material, body_parameters, body_problems,
                         check_step, guarded, read_config, tool_values_of)
from models.bodyconfig import BodyConfig
from models.reduction import DEFAULT_MODES, REDUCTIONS
from models.units.coarse import OUTSIDE, WHOLE, WHOLE_ROWS, CoarseUnit
from models.units.contact import DeviceWatch


class CoarseMesh(DerivedOutputs, Initialization):
    """The parent mesh without the active region, offering its Norton equivalent each step."""

    description = "Coarse parent mesh: provider of the region port"
    experiment = (0.0, 1.0, 0.01)

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        config = read_config(self.resources)
        self.config = BodyConfig.from_dict(config)
        w = self.width = config["width"]
        self.Z, self.S = np.zeros((w, w)), np.zeros((w, w))
        self.eq0, self.eq1, self.u0, self.v0, self.f_in = (np.zeros(w) for _ in range(5))
        self.t0, self.H, self.port_version, self.n = 0.0, 0.0, 0, 0
        self.n_handover = 3 * config["region_nodes"]
        # the tool port's inputs, one array: tool.position (picks the active region; the whole body's
        # contact point while no child is active), tool.f (the new child's start at a switch) and tool.f_eq
        # (what tool.f was solved against: optional, a consumer may not give it)
        self.tool_in = np.array([-1.0, -1.0, -1.0] + [0.0] * 6)
        self.release_u, self.release_v = np.zeros(self.n_handover), np.zeros(self.n_handover)
        self.release_region = -1
        self.active_region, self.handover_version = 0, 0
        self.n_field = 3 * config["parent_nodes"]
        self.unit = None
        v = self.Ports(self)
        self.regions = self.config.n_regions
        body_parameters(v, self, 0.01, "child region active at the start (-1: none)", self.regions, lowest=WHOLE)
        self.outside = "auto"
        v.text("outside", self, "outside", description="where a region's factors come from: own (factored for it), "
               "whole (from the whole parent's: one solve of the port's width per region) or auto (whole above "
               f"{WHOLE_ROWS} parent DOFs)")
        self.reduction, self.modes = "none", DEFAULT_MODES
        v.text("reduction", self, "reduction", description="none: a region's provider steps the parent outside it; "
               "modal: the outside reduced to its lowest modes and the static response to the port's loads (a "
               "step costs what the port's size does; statics exact; the basis kept on disk for the next start)")
        v.scalar("modes", self, "modes", PARAMETER, kind=Integer, low=0,
                 description="reduction = modal: the vibration modes kept beside the port's static modes")
        self._declare_region_port(v, w)
        v.scalar("overlap.wait", self, "overlap_wait", OUTPUT, kind=Integer, depends_on=["tool.position"],
                 description="1 when the next step must be waited for (it switches region, or the coarse mesh "
                 "renders the tool); 0: it may run while the children step (overlap = true)")
        v.scalar("energy", self, "energy", OUTPUT, description="kinetic + strain energy, J")
        v.vector("port_force_total", self, "port_total", 3, OUTPUT,
                 description="resultant of the port forces the child exerts on the parent, N")
        v.scalar("active_region", self, "active_region", OUTPUT, kind=Integer,
                 description="the region whose child is active; -1: none, the coarse mesh renders the tool")
        self._declare_handover(v)
        # the tool port: its outputs serve while the tool is over no child region (active_region = -1),
        # when the whole parent renders the contact at its own step; its inputs, always
        tool = v.fields(self, "tool_in", [("tool.position", (3,), "tool tip: picks the active region, m"),
                                          ("tool.f", (3,), "force of the tool on the body, N"),
                                          ("tool.f_eq", (3,), "(optional) the equivalent force tool.f was solved "
                                           "against, N")], INPUT)
        self.tool_position, self.tool_force, self.tool_f_eq = tool["tool.position"], tool["tool.f"], tool["tool.f_eq"]
        feed = ["tool.position"]
        v.fields(self, "tool_values", TOOL_OUTPUTS, OUTPUT, depends_on=feed)
        v.scalar("tool.version", self, "tool_version", OUTPUT, kind=Integer, depends_on=feed,
                 description="changes whenever tool.Z changes; 0 while a child renders")
        v.vector(ports.BODY_BOX, self, "body_box", 6, CALCULATED,
                 description="the body's box: lowest x, y, z, then highest, m")
        v.problems_output(self.check_parameters)
        self.ports = v
        self._position_refs = v.references(feed)
        self._positioned = False  # no tool position given yet: keep the active region
        self._contact_warned = False  # said once
        self._watch = DeviceWatch()  # what the device's inputs show of a broken port rule, said once each
        self._pipelining = False  # the pipelining outputs were read: each step computes them

    @property
    def body_box(self) -> np.ndarray:
        return np.concatenate(self.config.box())

    def _declare_region_port(self, v, w):
        """The region port's variables (the provider's side, padded to the width ``w``), with the pipelining
        data an overlapped step publishes."""
        v.matrix("region.Z", self, "Z", w, w, OUTPUT, description="equivalent impedance, N s/m")
        v.matrix("region.S", self, "S", w, w, OUTPUT, description="port spring: the parent's static stiffness at "
                 "the port (changes with Z), N/m; the child sees it beside the damper Z - H S / 2")
        v.vector(ports.region(ports.F_EQ0), self, "eq0", w, OUTPUT,
                 description="equivalent force line at t0 (its mean over the interval is the equivalent force), N")
        v.vector(ports.region(ports.F_EQ1), self, "eq1", w, OUTPUT, description="equivalent force line at t0 + H, N")
        v.vector("region.u", self, "u0", w, OUTPUT, description="port displacement at t0, m")
        v.vector("region.v", self, "v0", w, OUTPUT, description="port velocity at t0, m/s")
        v.scalar("region.t0", self, "t0", OUTPUT, description="start of the interval the data hold for, s")
        v.scalar("region.H", self, "H", OUTPUT, description="length of that interval, s")
        v.scalar("region.version", self, "port_version", OUTPUT, kind=Integer,
                 description="changes whenever Z changes (a region switch)")
        v.scalar("region.n", self, "n", OUTPUT, kind=Integer, description="live port DOFs (the rest is padding)")
        v.vector("region.f", self, "f_in", w, INPUT,
                 description="port force on the parent, its mean over [t0, t0 + H], N")
        if v.ARRAYS:  # pipelining (docs/design.md): moved only when this unit's step overlaps its child's
            v.vector("region.f_spec", self, "pipe_f_spec", w, OUTPUT,
                     description="the next interval's equivalent force from the speculative free step, N")
            v.vector("region.u_free", self, "pipe_u_free", w, OUTPUT,
                     description="free port displacement at t0 + H, m")
            v.vector("region.held", self, "pipe_held", w, OUTPUT, description="port force held over [t0, t0 + H], N")
            v.matrix("region.B1", self, "pipe_B1", w, w, OUTPUT,
                     description="the next equivalent force's change per change of the port force (with Z)")
            v.matrix("region.D", self, "pipe_D", w, w, OUTPUT,
                     description="the port displacement's change at t0 + H per change of the port force, m/N")

    def _declare_handover(self, v):
        """What a switch hands the new child (its start) and takes back from the old one, and the field."""
        v.vector("handover.u", self, "handover_u", self.n_handover, OUTPUT,
                 description="active region's parent-node displacements for its child's start, m")
        v.vector("handover.v", self, "handover_v", self.n_handover, OUTPUT, description="same, velocities, m/s")
        v.scalar("handover.version", self, "handover_version", OUTPUT, kind=Integer,
                 description="changes when a child should start from the hand-over")
        v.vector("release.u", self, "release_u", self.n_handover, INPUT,
                 description="the active child's state at its parent nodes, taken back on a switch, m")
        v.vector("release.v", self, "release_v", self.n_handover, INPUT, description="same, velocities, m/s")
        v.scalar("release.region", self, "release_region", INPUT, kind=Integer,
                 description="region the release values belong to (-1: none)")
        v.vector("field.u", self, "field", self.n_field, OUTPUT,
                 description="displacement of every parent node (node-major x, y, z; read at a visual rate), m")

    def inputs_changed(self, vrs):
        if not self._positioned and not self._position_refs.isdisjoint(vrs):
            self._positioned = True

    def check_parameters(self) -> list[str]:
        problems = body_problems(self, self.regions, lowest=WHOLE)
        if self.outside not in OUTSIDE:
            problems.append(f"outside must be one of {', '.join(OUTSIDE)}, got {self.outside!r}")
        if self.reduction not in REDUCTIONS:
            problems.append(f"reduction must be one of {', '.join(REDUCTIONS)}, got {self.reduction!r}")
        if self.modes < 0:
            problems.append(f"modes must be at least 0, got {self.modes}")
        return problems

    def _build(self):
        material, damping = body_material(self)
        self.unit = CoarseUnit(self.config.layers(), material, damping, self.step_size, self.width,
                               region=self.region_index, method=FMU_FACTORIZATION, outside=self.outside,
                               reduction=self.reduction, modes=self.modes)
        if self.prepare == "all":
            self.unit.prepare()  # no assembly mid-run (else each region's at its first switch)
        self.unit.start(0.0)
        self._publish()

    def do_step(self, current_time, step_size):
        return self.step_result(guarded(self, STEP, self._step, current_time, step_size), current_time + step_size)

    def _position(self):
        """The tool position the next step picks the region with; None before one was given."""
        return self.tool_position if self._positioned and np.all(np.isfinite(self.tool_position)) else None

    @property
    def overlap_wait(self) -> int:
        """1 when the next step, with the inputs as set, switches region or steps the whole parent (which
        renders the tool at its own step): its outputs are needed at once. Else 0: the child forms the next
        interval's equivalent itself from the pipelining data, and the step may run meanwhile."""
        u = self.unit
        if u is None or u.active == WHOLE:
            return 1
        position = self._position()
        return int(position is not None and u.region_for(position) != u.active)

    def _step(self, t, h):
        check_step(h, self.step_size)
        u = self.unit
        release = None
        if self.release_region == u.active != WHOLE:
            k = 3 * u.region_node_count(u.active)
            release = (self.release_u[:k], self.release_v[:k])
        position = self._position()
        self._warn_of_coarse_contact()
        self._watch_device(t, h)
        switches = u.switches
        f_eq = self.tool_f_eq.copy() if self.ports.was_set("tool.f_eq") else None  # optional
        u.step(self.f_in, position, release, self.tool_force.copy(), f_eq)
        if u.switches != switches:
            self.handover_version += 1
        self._publish()
        if self._pipelining:  # read after the step before: computed within the step, which may overlap
            self.derived("pipe_f_spec", self._pipeline)  # the children's (not when the master reads them)
        return True

    def _warn_of_coarse_contact(self):
        """Say once that the coarse mesh renders a contact: where no child region is, the force comes
        from the coarse mesh at its own resolution, which differs from a child's (stiffer under a point
        load: 57 against 43 mN for the same press on the paper's body)."""
        u = self.unit
        if u.active == WHOLE and not self._contact_warned and np.any(self.tool_force):
            self.log_warning(f"at t = {u.t0 + u.H:g} s the tool touches where no child region is: the coarse mesh "
                             "renders the contact there, at its own step and resolution (coarser than a child's: the "
                             "force differs from a child's by tens of percent; docs/design.md, 'Where no child region "
                             "is')")
            self._contact_warned = True

    def _watch_device(self, t, h):
        """Where the coarse mesh renders the contact, what the device's inputs show of a broken port rule
        (models.units.contact.DeviceWatch, as a child's facade does), said once each."""
        u = self.unit
        if u.active != WHOLE or not np.any(self.tool_force):
            return
        tool = u.tool_outputs(self.tool_position.copy())  # (this interval's, as the device had them)
        if tool:
            for message in self._watch.see(t, h, self.tool_force, self.tool_position, tool[ports.NORMAL]):
                self.log_warning(message)

    def _publish(self):
        """Outputs of the new interval: the port's every step, Z when the port changed; the rest
        (energy, resultant, hand-over, field) on first read, as most steps nobody reads them."""
        u = self.unit
        if self.port_version != u.version:
            self.Z[:], self.S[:] = u.padded(u.Z), u.padded(u.S)
        self.eq0[:], self.eq1[:] = u.padded(u.f_eq0), u.padded(u.f_eq1)
        self.u0[:], self.v0[:] = u.padded(u.u0), u.padded(u.v0)
        self.t0, self.H, self.port_version, self.n = u.t0, u.H, u.version, u.n
        self.active_region = u.active
        self.forget_outputs()

    def _tool(self) -> dict:
        """The tool port's outputs: Z row-major, f_eq0, f_eq1, t0, H, x, normal, v, u as registered, and
        the version; zeros and version 0 while a child is active (it offers the port then)."""
        u = self.unit
        tool = None if u is None or self._initializing else guarded(self, "tool outputs", u.tool_outputs,
                                                                   self.tool_position.copy())
        if not tool:  # None (a child renders), or False (failed: logged, the next step reports it)
            return {"tool_values": [0.0] * TOOL_SIZE, "tool_version": 0}
        return {"tool_values": tool_values_of(tool), "tool_version": int(tool["version"])}

    def _energy(self):
        return {"energy": 0.0 if self.unit is None else self.unit.energy()}

    def _port_total(self):
        u = self.unit
        if u is None or u.active == WHOLE:
            return {"port_total": np.zeros(3)}
        return {"port_total": u.port.force.reshape(-1, 3).sum(axis=0)}

    def _field(self):
        u = self.unit
        if u is None:
            return {"field": np.zeros(self.n_field)}
        if u.active == WHOLE:
            return {"field": u.field()}
        k = 3 * u.region_node_count(u.active)
        return {"field": u.field(self.release_u[:k] if self.release_region == u.active else None)}

    def _handover(self):
        out = {"handover_u": np.zeros(self.n_handover), "handover_v": np.zeros(self.n_handover)}
        if self.unit is not None and self.unit.active != WHOLE:
            hu, hv = self.unit.hand_over()
            out["handover_u"][: hu.size], out["handover_v"][: hv.size] = hu, hv
        return out

    def _pipeline(self):
        """The pipelining data of the interval the outputs hold for (CoarseUnit.pipeline_data: one
        speculative step), padded; zeros over no region."""
        w = self.width
        out = {"pipe_f_spec": np.zeros(w), "pipe_u_free": np.zeros(w), "pipe_held": np.zeros(w),
               "pipe_B1": np.zeros((w, w)), "pipe_D": np.zeros((w, w))}
        if not self._pipelining and self.unit is not None and not self._initializing:
            self._pipelining = True  # from now on every step computes them; every prepared region's B1 now
            self.unit.prepare_pipelines()
        data = None if self.unit is None or self._initializing else self.unit.pipeline_data()
        if data is not None:
            u = self.unit
            out["pipe_f_spec"], out["pipe_u_free"], out["pipe_held"] = (u.padded(data[k]) for k in
                                                                         ("spec", "u_free", "held"))
            out["pipe_B1"], out["pipe_D"] = u.padded(data["pipeline"].B1), u.padded(data["pipeline"].D)
        return out

    pipe_f_spec = property(lambda self: self.derived("pipe_f_spec", self._pipeline))
    pipe_u_free = property(lambda self: self.derived("pipe_u_free", self._pipeline))
    pipe_held = property(lambda self: self.derived("pipe_held", self._pipeline))
    pipe_B1 = property(lambda self: self.derived("pipe_B1", self._pipeline))
    pipe_D = property(lambda self: self.derived("pipe_D", self._pipeline))
    energy = property(lambda self: self.derived("energy", self._energy))
    port_total = property(lambda self: self.derived("port_total", self._port_total))
    handover_u = property(lambda self: self.derived("handover_u", self._handover))
    handover_v = property(lambda self: self.derived("handover_v", self._handover))
    field = property(lambda self: self.derived("field", self._field))
    tool_values = property(lambda self: self.derived("tool_values", self._tool))
    tool_version = property(lambda self: self.derived("tool_version", self._tool))

    def _get_fmu_state(self):
        return {"unit": self.unit.state(), "f_in": self.f_in.copy(), "handover_version": self.handover_version,
                "positioned": self._positioned}

    def _set_fmu_state(self, state):
        self.unit.restore(state["unit"])
        self.f_in[:] = state["f_in"]
        self.handover_version, self._positioned = state["handover_version"], state["positioned"]
        self._publish()
