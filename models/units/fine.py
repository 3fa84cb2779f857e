"""The fine mesh unit: consumer of the `region` port, provider of the `tool` port at the contact point."""

import dataclasses

import numpy as np

import ports
from scipy.spatial import cKDTree

from models.coupled import CoupledBody
from models.errors import ModelError
from models.fe.solvers import check_precision
from models.newmark import k_product, mass_factor
from models.norton import MeanConsumer
from models.units.contact import ContactPoint, ToolPort, region_surface
from models.units.handover import ChildStart


# The child's Newmark scheme (models.newmark.scheme): a little numerical dissipation, so that what a
# hand-over or a cut excites in its heavily damped high modes dies out instead of ringing at period 2h
# (with average acceleration, 27-51 mN to the end of a run, tests/test_outside_regions.py); 0.02 settles
# it and changes the rendered force of the palpation slide by less than the tests' bounds.
CHILD_DISSIPATION = 0.02


class FineUnit:
    """The child region's fine mesh between the parent (slower) and the tool (faster).

    Region inputs (from the parent, held for [t0, t0 + H]): Z (n x n), f_eq0, f_eq1, u (the parent's
    port displacement at t0), version, and S (n x n), the parent's port spring (zeros: none). Tool side:
    the contact point is the free-surface point under the tool tip (models.units.contact); the unit
    offers the tool port's Z (3 x 3) and equivalent forces over its own step h.

    The tool's equivalent forces for [t, t + h] need the parent's newest data, so they are computed
    when first asked for (``tool_outputs``), after the region inputs of time t are set: a direct
    feedthrough. ``step(t, tool_position, tool_force)`` then completes the step with the tool's port force.
    """

    def __init__(self, layers, material, damping, h: float, region: int, width: int, method=None,
                 precision="double", dissipation: float = CHILD_DISSIPATION):
        self.precision = check_precision(precision)  # of the child's dense products (models.fe.solvers)
        self.dissipation = float(dissipation)  # the child's Newmark scheme (models.newmark.scheme)
        self.body = CoupledBody(layers, region, material, damping)
        self.region_index = region
        self.n = self.body.port_consumer.size
        if self.n > width:
            raise ModelError(f"region {region} has {self.n} port DOFs, more than the port width {width}")
        self.width, self.h, self.method = width, h, method
        self.region_in = dict(Z=np.zeros((self.n, self.n)), f_eq0=np.zeros(self.n), f_eq1=np.zeros(self.n),
                              u=np.zeros(self.n), t0=0.0, H=0.0, version=0, S=np.zeros((self.n, self.n)))
        mesh = self.body.region.mesh
        self.tool = ToolPort(self.body.consumer_prolongation, None)
        self._set_surface(mesh.boundary_faces())
        self.parent_nodes = self.body.region.parent_nodes
        distance, self._parent_fine = cKDTree(mesh.nodes).query(layers.parent.nodes[self.parent_nodes])
        if distance.max() > 1e-9 * np.ptp(mesh.nodes, axis=0).max():
            raise ModelError(f"region {region}: some parent nodes are not fine nodes (use an even subdivision), "
                             "so the child cannot hand its state back")
        pick = (3 * self._parent_fine[:, None] + np.arange(3)).ravel()
        self._release_rows = self.body.consumer_prolongation[pick]  # fine DOFs at the parent nodes
        self.consumer = None
        self._built_version = None
        self._started_t0 = None
        self._start = None  # ChildStart of the current child system, for take_over
        self._started_here = False  # the pending free step started a coarse interval
        self._interval_before = None  # the consumer's f_eq and interval start before that
        self._force_terms = None  # (theta, the consumer's force terms) of the last step's end, for region_force
        self._pipeline_in = None  # the parent's pipelining data for the current region inputs (set_pipeline)
        self._pipeline_used = None  # those that came with the interval now running
        self.pipelined_intervals = 0  # intervals whose equivalent this unit formed itself
        self.pipeline_mismatch = 0.0  # the largest difference between what it formed and what the parent sent, N
        self.time = 0.0

    def prepare(self):
        """Assemble and factor what the child needs before its first step (its matrices, its start from
        a hand-over, its steppers' stiffness product and mass factor), so that a switch to it in the
        middle of a run does not: only the factor with the parent's impedance waits for the region data."""
        self._csys = csys = self.consumer_system()
        if self._start is None or self._start.system is not csys:
            self._start = ChildStart(self.body, csys, self.tool.touch, self.method).prepare()
        k_product(csys.stepper_parts, csys.K, self.precision)  # what the child's steppers share
        mass_factor(csys.stepper_parts, csys.M, csys.bc, self.method)
        return self

    def _set_surface(self, faces):
        self.tool.touch = region_surface(self.body.region, faces)

    # --- region side ---------------------------------------------------------------------------
    def set_region(self, Z, f_eq0, f_eq1, u, t0, H, version, S=None):
        """Region port inputs; only the first n entries of padded vectors are used. ``S``: the parent's
        port spring (its static stiffness at the port, moving with the version as Z does); None or zeros:
        none, the child sees the damper Z alone (docs/design.md, "The port's spring")."""
        n = self.n
        S = np.zeros((n, n)) if S is None else np.asarray(S, dtype=float)[:n, :n]
        self.region_in = dict(Z=np.asarray(Z, dtype=float)[:n, :n], f_eq0=np.asarray(f_eq0, float)[:n],
                              f_eq1=np.asarray(f_eq1, float)[:n], u=np.asarray(u, float)[:n], t0=float(t0),
                              H=float(H), version=int(version), S=S)

    def set_pipeline(self, data):
        """The parent's pipelining data that come with the current region inputs
        (``CoarseUnit.pipeline_data``, or None). At the next interval's start the unit forms that
        interval's equivalent itself from them and its own port force (models.norton.Pipeline) and steps
        with it instead of the parent's, which it only compares (``pipeline_mismatch``)."""
        self._pipeline_in = data

    def _ensure_consumer(self):
        r = self.region_in
        if self.consumer is not None and r["version"] == self._built_version:
            return
        csys = self.consumer_system()
        if self._reusable(csys):  # the parent's port again, as it was (a return to this region)
            self._built_version, self._started_t0, self._force_terms = r["version"], None, None
            self.consumer.f_eq0 = self.consumer.f_eq1 = np.zeros(self.n)  # as a new one: no interval yet
            self.consumer.reset_interval()
            return
        self._csys = csys
        previous, carried = self.consumer, False
        spring = self._spring()
        self.consumer = MeanConsumer(csys.M, csys.C, csys.K, self.h, self.body.port_consumer, r["Z"],
                                     bc=csys.bc, method=self.method, rayleigh=csys.rayleigh, precision=self.precision,
                                     parts=csys.stepper_parts, dissipation=self.dissipation, spring=spring, H=r["H"] if spring is not None else None)
        if previous is not None:
            old, s = previous.stepper, self.consumer.stepper
            s.u, s.v, s.a, s.steps = old.u.copy(), old.v.copy(), old.a.copy(), old.steps
            s.u[s.bc.fixed] = s.v[s.bc.fixed] = s.a[s.bc.fixed] = 0.0
            if _same_port(previous, self.consumer):  # the same port (a cut): its interval goes on
                self.consumer.set_interval_state(previous.interval_state())
                carried = True
        self._built_version = r["version"]
        if not carried:  # (a cut mid-interval does not start the interval again)
            self._started_t0, self._force_terms = None, None
        self.tool.attach(self.consumer.stepper)

    def _reusable(self, csys) -> bool:
        """Whether the consumer can stay as it is for a new version of the region port: the same child
        system and the same parent impedance. A parent hands its region the same port each time the
        region becomes active again, and factoring the child anew with it took 20-30 ms of the tick
        that switched back (a haptic loop runs 1 ms ticks)."""
        if self.consumer is None or csys is not self._csys:
            return False
        r, c, spring = self.region_in, self.consumer, self._spring()
        return np.array_equal(r["Z"], c.matrix) and _same_spring(spring, r["H"], c.spring, c.H)

    def _spring(self):
        """The parent's port spring from the region inputs, or None (not given: zeros)."""
        S = self.region_in["S"]
        return S if S.size and np.any(S) else None

    def consumer_system(self):
        """The child's matrices (a cutting unit returns them without the cut elements)."""
        return self.body.consumer

    def _theta(self, t_end):
        r = self.region_in
        t0 = r["t0"] if self._started_t0 is None else self._started_t0
        return 1.0 if r["H"] <= 0 else min(max((t_end - t0) / r["H"], 0.0), 1.0)

    def _interval_start(self, t) -> tuple[float, bool]:
        """(start of the coarse interval that step [t, t + h] belongs to, whether the region data are one
        interval behind it). A parent that steps while its child does (an overlapped parent, docs/design.md,
        "Overlapping the coarse mesh's step") delivers the data of interval k during interval k + 1, with
        the pipelining data of k + 1; the child then forms k + 1's equivalent itself."""
        r = self.region_in
        H, tol = r["H"], 1e-6 * self.h
        if H <= 0 or t < r["t0"] + H - tol or self._pipeline_in is None:
            # (without pipelining data: a master that reads the outputs before it sets the new region data,
            # as libcosim's observers do, gets the last interval's end; the outputs follow the new data)
            return r["t0"], False
        if t >= r["t0"] + 2 * H - tol:
            raise ModelError(f"region {self.region_index}: at t = {t:g} s the parent's region data are for "
                             f"[{r['t0']:g}, {r['t0'] + H:g}] s, more than one interval old")
        return r["t0"] + H, True

    # --- hand-over and release ---------------------------------------------------------------------
    def _now(self) -> tuple[np.ndarray, np.ndarray]:
        """(u, v) of the child at its time, also while the free step of the next one is pending."""
        if self.tool.pending is not None:
            return self.tool.committed()
        s = self.consumer.stepper
        return s.u, s.v

    def release(self) -> tuple[np.ndarray, np.ndarray]:
        """(u, v) of the child at its region's parent nodes (``parent_nodes`` order, 3 per node)."""
        if self.consumer is None:
            n = 3 * self.parent_nodes.size
            return np.zeros(n), np.zeros(n)
        u, v = self._now()
        return self._release_rows @ u, self._release_rows @ v

    def fine_displacement(self) -> np.ndarray:
        """Displacement of every fine node (n_fine_dofs,), m."""
        if self.consumer is None:
            return np.zeros(self.body.region.mesh.n_dofs)
        return self.body.consumer_prolongation @ self._now()[0]

    def take_over(self, u_parent, v_parent, tool_force=None, tool_position=None):
        """Start from the parent's state at the region's parent nodes (``parent_nodes`` order); with the
        tool's force on the body (3,) at ``tool_position``, the interior is its static shape under that
        force (models.units.handover)."""
        self._ensure_consumer()
        if self._start is None or self._start.system is not self._csys:
            self._start = ChildStart(self.body, self._csys, self.tool.touch, self.method)
        u, v, point, load = self._start.state(u_parent, v_parent, tool_force, tool_position)
        self.consumer.reset_interval()  # a new start: no interval, no reserve, no port load held yet
        f0 = self.consumer.load(0.0)
        if point is not None:
            self.tool.attach(self.consumer.stepper, point, tool_force)
            f0 = f0 + load
        self.consumer.stepper.initialize(u, v, f0)
        self.tool.pending, self._force_terms = None, None

    # --- tool side -----------------------------------------------------------------------------
    @property
    def contact(self):
        return self.tool.contact

    @property
    def contact_node(self):
        return None if self.tool.contact is None else self.tool.contact.node

    def contact_point_for(self, position) -> ContactPoint:
        return self.tool.touch.point_for(position)

    def tool_outputs(self, tool_position, t: float) -> dict:
        """Tool port data for [t, t + h]: Z, f_eq0, f_eq1, x, normal, u, v, version (free step on first call)."""
        if self.tool.pending is None:
            self._ensure_consumer()
        return self.tool.outputs(self.consumer.stepper, tool_position, t, self.h, lambda: self._region_load(t))

    def _region_load(self, t):
        r = self.region_in
        start, behind = self._interval_start(t)
        self._started_here = self._started_t0 != start
        if self._started_here:
            self._interval_before = (self.consumer.interval_state(), self._started_t0, self._pipeline_used,
                                     self.pipelined_intervals, self.pipeline_mismatch)
            if behind:  # the parent's data of the interval that ended came with those of this one
                formed = self._formed(self._pipeline_in, compare=False)
                if formed is None:
                    raise ModelError(f"region {self.region_index}: at t = {t:g} s the region data are one "
                                     "interval behind and their pipelining data are of another region version")
            else:
                formed = self._formed(self._pipeline_used) or (r[ports.F_EQ0], r[ports.F_EQ1], r[ports.U])
            f_eq0, f_eq1, u = formed
            self.consumer.start_interval(f_eq0, f_eq1, r["H"] or None, u if r["H"] > 0 else None)
            self._started_t0 = start
            self._pipeline_used = self._pipeline_in
        return self.consumer.load(self._theta(t + self.h))

    def _formed(self, data, compare=True):
        """(f_eq0, f_eq1, u) of the interval starting now, formed from ``data``, the pipelining data that
        came with the interval that ended (same region version), and this unit's port force over it;
        None without them. ``compare``: the parent's own data for it are at hand, to measure against."""
        r = self.region_in
        if data is None or data["version"] != r["version"] or self._started_t0 is None:
            return None
        formed = data["pipeline"].next_interval((self.consumer.f_eq0, self.consumer.f_eq1), data["spec"],
                                                data["u_free"], data["held"], self.consumer.port_force())
        if compare:
            self.pipeline_mismatch = max(self.pipeline_mismatch, *(
                float(np.abs(a - b).max()) for a, b in zip(formed[:2], (r[ports.F_EQ0], r[ports.F_EQ1]))))
        self.pipelined_intervals += 1
        return formed

    def discard_tool_outputs(self):
        """Forget the free step ``tool_outputs`` took: its inputs (region data, tool position) changed
        before the step, so the outputs must follow the new ones (they depend on them directly)."""
        if self.tool.pending is None:
            return
        self.tool.discard()
        if self._started_here:
            interval, self._started_t0, self._pipeline_used, self.pipelined_intervals, self.pipeline_mismatch = \
                self._interval_before
            self.consumer.set_interval_state(interval)

    def step(self, t: float, tool_position, tool_force, tool_f_eq=None):
        """Complete the step [t, t + h] with the tool's port force (3,) at t + h, solved against the
        equivalent force ``tool_f_eq`` (the consumer's tool.f_eq; None: not known)."""
        self.tool_outputs(tool_position, t)
        self.tool.complete(tool_force, tool_f_eq)
        self.time = t + self.h
        theta = self._theta(self.time)
        self.consumer.after_step(theta)
        self._force_terms = (theta, self.consumer.force_terms())

    def region_force(self) -> np.ndarray:
        """lambda on the region port at the current time (padded to the port width), N: the state at the
        unit's time with the interval's terms at the end of its last step, also after new region data
        arrived or while the next free step is pending (which may have started a new interval)."""
        out = np.zeros(self.width)
        if self.consumer is None:
            return out
        if self._force_terms is None:  # no step since the state was set (a new child, a take-over)
            out[: self.n] = self.consumer.port_force(self._theta(self.time))
            return out
        theta, f_eq = self._force_terms  # (a new consumer, with another matrix, forgets them)
        out[: self.n] = self.consumer.port_force(theta, self.consumer.port_state(*self._now()), f_eq)
        return out

    def energy(self) -> float:
        return sum(self.consumer.energy(*self._now())) if self.consumer is not None else 0.0

    def state(self) -> dict:
        """Everything that evolves, for save and restore."""
        s = self.consumer.stepper if self.consumer is not None else None
        copy = (lambda d: None if d is None else {k: np.copy(v) for k, v in d.items()})  # noqa: E731
        return dict(region_in=copy(self.region_in), time=self.time, tool=self.tool.state(),
                    stepper=None if s is None else (s.u.copy(), s.v.copy(), s.a.copy(), s.steps),
                    interval=None if s is None else _copied(self.consumer.interval_state()),
                    started=self._started_t0, started_here=self._started_here,
                    interval_before=_copied(self._interval_before),
                    pipeline=_copied((self._pipeline_in, self._pipeline_used, self.pipelined_intervals,
                                      self.pipeline_mismatch)),
                    force_terms=_copied(self._force_terms))

    def restore(self, state: dict):
        self.region_in = {k: np.copy(v) for k, v in state["region_in"].items()}
        if state["stepper"] is None:
            return
        self._ensure_consumer()
        s = self.consumer.stepper
        s.u, s.v, s.a = (np.copy(x) for x in state["stepper"][:3])
        s.steps = state["stepper"][3]
        self.consumer.set_interval_state(_copied(state["interval"]))
        self._started_t0 = state["started"]
        self._started_here, self._interval_before = state["started_here"], _copied(state["interval_before"])
        self._pipeline_in, self._pipeline_used, self.pipelined_intervals, self.pipeline_mismatch = \
            _copied(state["pipeline"])
        self.tool.restore(state["tool"], s)
        self.time, self._force_terms = state["time"], _copied(state["force_terms"])


def _same_port(a: MeanConsumer, b: MeanConsumer) -> bool:
    """Whether two consumers see the same parent port (Z, and the spring and the step it goes with)."""
    return np.array_equal(a.matrix, b.matrix) and _same_spring(a.spring, a.H, b.spring, b.H)


def _same_spring(spring_a, H_a, spring_b, H_b) -> bool:
    if spring_a is None or spring_b is None:
        return spring_a is None and spring_b is None
    return H_a == H_b and np.array_equal(spring_a, spring_b)


def _copied(x):
    """A copy of a state's arrays, through the dicts, tuples and lists that hold them."""
    if isinstance(x, np.ndarray):
        return x.copy()
    if isinstance(x, dict):
        return {k: _copied(v) for k, v in x.items()}
    if isinstance(x, (tuple, list)):
        return type(x)(_copied(v) for v in x)
    if dataclasses.is_dataclass(x):
        return dataclasses.replace(x, **{f.name: _copied(getattr(x, f.name)) for f in dataclasses.fields(x)})
    return x
