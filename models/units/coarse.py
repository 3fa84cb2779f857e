"""The coarse mesh unit: provider of the `region` port for the active child region, and its switches."""

import numpy as np

from models.coupled import CoupledBody
from models.errors import ModelError
from models.fe.solvers import factorize
from models.newmark import Newmark, effective_matrix
from models.norton import MeanProvider, Pipeline, spring_from_flexibility
from models.outside import OutsideFactor
from models import reduction as reductions
from models.units.contact import region_surface
from models.units.handover import ChildStart
from models.units.whole import WholeBody

WHOLE = -1  # the active "region" when the tool is over none: the whole parent renders the tool itself
# parent DOFs above which a region's provider takes its factors from the whole parent's (models.outside):
# there a region's own two factorizations take tens of seconds (36k DOFs: about 40 s each), while below a
# few thousand they take milliseconds and the n x k blocks W (two per region) would only cost memory
WHOLE_ROWS = 20_000
OUTSIDE = ("auto", "own", "whole")  # CoarseUnit's outside choices


def node_dofs(nodes) -> np.ndarray:
    return (3 * np.asarray(nodes, dtype=np.int64)[:, None] + np.arange(3)).ravel()


def xy_boxes(layers) -> list[tuple]:
    """Per child region, the (lo, hi) x-y corners where the tool is over it: the layers' tool boxes
    (automatic regions), else the rectangle of the region's parent nodes."""
    if layers.tool_boxes is not None:
        return [(np.asarray(lo, dtype=float), np.asarray(hi, dtype=float)) for lo, hi in layers.tool_boxes]
    return [(p.min(0), p.max(0)) for p in (layers.parent.nodes[r.parent_nodes][:, :2] for r in layers.regions)]


def pick_region(boxes, active: int, position, hysteresis: float = 0.1) -> int:
    """The region the tool tip is deepest inside, in x and y, of ``boxes`` ((lo, hi) x-y corners per
    region): the ``active`` one unless another is deeper by ``hysteresis`` times the region's size;
    WHOLE when the tool is over none (no child models that place), the active one when there is no
    position.

    Adjacent regions switch just past their common border; overlapping ones in the middle of the
    overlap, where both children resolve the tool equally far from their interfaces. From WHOLE a
    region is entered once the tool is inside it by the hysteresis."""
    if position is None or not np.all(np.isfinite(position)):
        return active
    xy = np.asarray(position, dtype=float)[:2]
    depth = np.array([np.min(np.minimum(xy - lo, hi - xy)) for lo, hi in boxes])
    best = int(np.argmax(depth))
    lo, hi = boxes[best]
    margin = hysteresis * np.min(hi - lo)
    if active == WHOLE:
        return best if depth[best] > margin else WHOLE
    if depth[active] < 0 and depth[best] <= 0:
        return WHOLE
    if depth[best] <= 0 or depth[best] - depth[active] <= margin:
        return active
    return best


class CoarseUnit:
    """The parent without the active region, offering its Norton equivalent at step H; over no region
    (``active == WHOLE``) the whole parent, offering the tool port itself at step H (models.units.whole).

    Args:
        layers: the multi-layer body; material, damping: as for CoupledBody.
        H: communication step, s.
        width: port width (the largest region's port DOF count); outputs are zero-padded to it.
        region: index of the region active at the start (WHOLE: none).
        hysteresis: fraction of a region's size the tool must be inside another region before switching
            to it (leaving every region switches to WHOLE at once).
        outside: how a region's provider gets its factors: "own" (factored for the region), "whole" (from
            the whole parent's, models.outside: a k-column solve instead of two factorizations), or "auto":
            "whole" for a parent of more than WHOLE_ROWS DOFs.
        reduction: "none" (the default: a region's provider steps the parent outside it) or "modal" (it
            steps the outside reduced to its ``modes`` lowest vibration modes and the static response to the
            port's loads, models.reduction: a coarse step then costs what the port's size does, statics stay
            exact, and the basis is kept on disk for the next start). With "modal" the whole parent, which
            renders the tool over no region, is factored at the first time the tool leaves every region.

    After ``start()`` the outputs hold for [t0, t0 + H]; ``step(port_force, tool_position, release)``
    takes the child's port force at t0 + H, corrects, switches region if the tool asks for it, and
    predicts the next interval.
    """

    def __init__(self, layers, material, damping, H: float, width: int, region: int = 0, method=None,
                 hysteresis: float = 0.1, outside: str = "auto", reduction: str = "none",
                 modes: int = reductions.DEFAULT_MODES):
        if outside not in OUTSIDE:
            raise ModelError(f"outside must be one of {', '.join(OUTSIDE)}, got {outside!r}")
        if reduction not in reductions.REDUCTIONS:
            raise ModelError(f"reduction must be one of {', '.join(reductions.REDUCTIONS)}, got {reduction!r}")
        if int(modes) != modes or modes < 0:
            raise ModelError(f"modes must be a whole number of at least 0, got {modes!r}")
        self.reduction, self.modes = reduction, int(modes)
        self._bases = {}  # region -> its ReducedSystem ("modal")
        self.basis = None  # the active region's ReducedSystem ("modal"), else None
        self.cache_hits = 0  # regions whose basis came from the disk cache
        self.layers, self.material, self.damping, self.H, self.width = layers, material, damping, H, width
        self.method, self.hysteresis = method, hysteresis
        self.outside = ("whole" if layers.parent.n_dofs > WHOLE_ROWS else "own") if outside == "auto" else outside
        self._ports: dict[int, tuple] = {}
        self._relaxations = {}  # (new region's body, old region's inner nodes) -> what _relax solves with
        self._pipelines = {}  # region -> its port's Pipeline (B1, D), formed on first need
        self._statics = None  # the whole parent's K factor and its free DOFs (outside = "whole"), _whole_statics
        n_dofs = layers.parent.n_dofs
        self.full_u, self.full_v = np.zeros(n_dofs), np.zeros(n_dofs)
        self.boxes = xy_boxes(layers)
        self.version = 0
        self.t0 = 0.0
        self.active = None
        self.switches = 0
        self.whole = None  # WholeBody, made on first need (prepare makes it)
        self.n = 0
        if region == WHOLE:
            self._enter_whole(None, None)
        else:
            self._activate(region, lam=None)

    def prepare(self):
        """Build every region's port, its stepper's mass factor and child start now (else at its first
        switch, mid-run)."""
        for region in range(len(self.layers.regions)):
            _, port, start = self._port_for(region)
            port.stepper.prepare()
            start.prepare()
        if self.reduction == "none":  # reduced, the whole parent's factor waits for the tool to leave the regions
            self._whole_body().prepare()
        return self

    def prepare_pipelines(self):
        """Form the pipelining matrices (B1, D) of every region built so far now, not at its first switch
        (on the large body about 3 s each: one solve of the port's width of columns)."""
        for region, (_, port, _) in self._ports.items():
            self._pipeline_of(region, port)
        return self

    def _pipeline_of(self, region, port) -> Pipeline:
        """``region``'s Pipeline (B1, D of its ``port``), formed on first need and kept."""
        if region not in self._pipelines:
            self._pipelines[region] = Pipeline(*port.pipeline_matrices())
        return self._pipelines[region]

    def _whole_body(self) -> WholeBody:
        if self.whole is None:
            self.whole = WholeBody(self.layers, self.material, self.damping, self.H, self.method)
        return self.whole

    def _enter_whole(self, tool_force, tool_position):
        """No child region: the whole parent from ``full_u``, ``full_v`` (every parent node current)."""
        self._whole_body().start(self.full_u, self.full_v, tool_force, tool_position)
        self.active, self.n = WHOLE, 0
        self.version += 1

    # --- the active region ---------------------------------------------------------------------
    def _port_for(self, region):
        if region not in self._ports:
            body = CoupledBody(self.layers, region, self.material, self.damping)
            n = body.port_provider.size
            if n > self.width:
                raise ModelError(f"region {region} has {n} port DOFs, more than the port width {self.width}")
            port = self._reduced_port(region, body) if self.reduction == "modal" else self._provider_port(body)
            start = ChildStart(body, body.consumer, region_surface(body.region), self.method)
            self._ports[region] = (body, port, start)
        return self._ports[region]

    def _provider_port(self, body) -> MeanProvider:
        """The region's provider port: its stepper factored for it, or (outside = "whole") with factors
        derived from the whole parent's (models.outside), which the whole body keeps anyway."""
        system = body.provider
        if self.outside == "own":
            return MeanProvider(system.stepper(self.H, self.method), body.port_provider)
        whole = self._whole_body().stepper
        K_region, M_region = body.region_matrices
        effective_region = effective_matrix(M_region, self.damping.matrix(M_region, K_region), K_region, self.H,
                                            whole.gamma, whole.beta)
        outside_free = node_dofs(body.region.outside_nodes)[system.bc.free]
        effective = OutsideFactor(whole.factor, whole.bc.free, outside_free, effective_region)
        masses = OutsideFactor(whole.mass_factorization(), whole.bc.free, outside_free, M_region)
        stepper = Newmark(system.M, system.C, system.K, self.H, bc=system.bc, method=self.method,
                          rayleigh=system.rayleigh, parts={("mass factor", self.method): masses}, factor=effective)
        port_free = np.searchsorted(system.bc.free, body.port_provider)  # the port among the free DOFs
        response = effective.columns(port_free)
        # the port's spring, the outside's static stiffness at the port, from the whole parent's K factor
        statics = OutsideFactor(*self._whole_statics(), outside_free, K_region)
        spring = spring_from_flexibility(statics.columns(port_free)[port_free])
        return MeanProvider(stepper, body.port_provider, response=response, gram=response[port_free], spring=spring)

    def _reduced_port(self, region, body) -> MeanProvider:
        """The region's provider on the outside reduced to its basis (models.reduction), from the disk
        cache when a basis of the same matrices is there; else built with a factor of the outside's K."""
        system = body.provider

        def make_solve():
            # one factor of the whole parent's K serves every region's outside (models.outside): on the large
            # body each outside's own factor took 16 s
            if self.outside == "whole":
                outside_free = node_dofs(body.region.outside_nodes)[system.bc.free]
                return OutsideFactor(*self._whole_statics(), outside_free, body.region_matrices[0]).solve
            return factorize(system.bc.reduce(system.K), self.method).solve

        basis, hit = reductions.cached(system, body.port_provider, make_solve, self.modes)
        self._bases[region] = basis
        self.cache_hits += hit
        return MeanProvider(basis.stepper(self.H, self.method), interpolation=basis.L)

    def _physical(self, x) -> np.ndarray:
        """The outside's state of every outside DOF from the active provider's (reduced: T q)."""
        return x if self.basis is None else self.basis.physical(x)

    def _whole_statics(self):
        """(the whole parent's K factored on its free DOFs, those DOFs): once, on first need, for the regions'
        port springs (outside = "whole") and their reduced bases. From the parent's K itself, not the whole
        body's stepper, whose effective matrix a reduced outside would not need factored too."""
        if self._statics is None:
            from models.coupled import parent_matrices
            from models.fe import Dirichlet

            parent = self.layers.parent
            bc = Dirichlet(parent.n_dofs, node_dofs(self.layers.parent_fixed_nodes()))
            K, _ = parent_matrices(parent, self.material)
            self._statics = (factorize(bc.reduce(K), self.method), bc.free)
        return self._statics

    def _activate(self, region, lam):
        if not 0 <= region < len(self.layers.regions):
            raise ModelError(f"no child region {region}; there are {len(self.layers.regions)}")
        self.body, self.port, _ = self._port_for(region)
        self.basis = self._bases.get(region)
        self.active, self.n = region, self.body.port_provider.size
        self.version += 1
        s = self.port.stepper
        dofs = node_dofs(self.body.region.outside_nodes)
        u, v = self.full_u[dofs], self.full_v[dofs]
        if self.basis is not None:  # the basis's part of the outside's state
            u, v = self.basis.project(u), self.basis.project(v)
        lam = np.zeros(self.n) if lam is None else lam
        s.initialize(u, v, self.port.L.T @ lam)
        self.port.force = lam

    def region_for(self, position) -> int:
        """The region the tool is over (pick_region with this unit's boxes, active region and hysteresis)."""
        return pick_region(self.boxes, self.active, position, self.hysteresis)

    def switch(self, region: int, release=None, tool_force=None, tool_position=None):
        """Make ``region`` active at the current coarse point.

        ``release``: (u, v), the old child's displacement and velocity at the old region's parent nodes
        (``parent_nodes`` order of the region, 3 per node); without it those nodes keep their last parent
        values. The new port starts from the force the new child will exert when it starts from the
        hand-over with the tool's force (3,) at ``tool_position`` (models.units.handover).
        """
        if self.active == WHOLE:  # every parent node is the whole body's
            self.full_u[:], self.full_v[:] = (x.copy() for x in self.whole.now())
            inner = None
        else:
            s, old = self.port.stepper, self.body.region
            outside = node_dofs(old.outside_nodes)
            self.full_u[outside], self.full_v[outside] = self._physical(s.u), self._physical(s.v)
            inner = np.setdiff1d(old.parent_nodes, old.outside_nodes)
            if release is not None:
                pos = np.searchsorted(old.parent_nodes, inner)
                u_rel, v_rel = (np.asarray(x, dtype=float).reshape(-1, 3) for x in release)
                self.full_u[node_dofs(inner)] = u_rel[pos].ravel()
                self.full_v[node_dofs(inner)] = v_rel[pos].ravel()
        if region == WHOLE:
            self._enter_whole(tool_force, tool_position)
            self.switches += 1
            return
        body, _, start = self._port_for(region)
        if inner is not None and release is not None:
            self._relax(body, inner)
        dofs = node_dofs(body.region.parent_nodes)
        u, v, _, _ = start.state(self.full_u[dofs], self.full_v[dofs], tool_force, tool_position)
        self._activate(region, lam=start.reaction(u, v))
        self.switches += 1

    def _relax(self, body, inner_old):
        """Put the old region's released nodes that the new provider owns (not its port) in static
        equilibrium with the rest of the provider, displacements and velocities: sampled from the fine
        field, they strain the coarse bricks far from any coarse equilibrium, and the coarse step's
        undamped period-2H mode then rings in the port force (measured on the paper's slide: the port
        force's x-resultant still swung by 3.4 mN 0.1-0.25 s after the switch without this, 1.4 mN with it)."""
        r = body.region
        key = (id(body), inner_old.tobytes())  # the same pair of regions: the same released nodes
        if key not in self._relaxations:  # factored once per pair: a switch runs inside the haptic loop
            released = np.setdiff1d(np.intersect1d(inner_old, r.outside_nodes), r.shared_nodes)
            if not released.size:
                self._relaxations[key] = None
            else:
                K = body.provider.K
                pos = node_dofs(np.searchsorted(r.outside_nodes, released))
                fixed = body.provider.bc.fixed
                pos = np.setdiff1d(pos, fixed)
                rest = np.setdiff1d(np.arange(K.shape[0]), np.union1d(pos, fixed))
                self._relaxations[key] = (pos, rest, factorize(K[pos][:, pos].tocsc(), self.method), K[pos][:, rest])
        if self._relaxations[key] is None:
            return
        pos, rest, factor, K_coupling = self._relaxations[key]
        outside = node_dofs(r.outside_nodes)
        for full in (self.full_u, self.full_v):
            x = full[outside]
            x[pos] = factor.solve(-(K_coupling @ x[rest]))
            full[outside] = x

    def region_node_count(self, region: int) -> int:
        return self.layers.regions[region].parent_nodes.size

    def field(self, release_u=None) -> np.ndarray:
        """Displacement of every parent node (n_parent_dofs,), m: the provider's, and inside the active
        region the child's released values when given (else the last parent values there). A field to show:
        on a reduced outside formed in single precision (ReducedSystem.shown)."""
        if self.active == WHOLE:
            return self.whole.now()[0].copy()
        u = self.full_u.copy()
        shown = self.outside_u0 if self.basis is None else self.basis.shown(self.outside_u0)
        u[node_dofs(self.body.region.outside_nodes)] = shown
        if release_u is not None:
            nodes = self.body.region.parent_nodes
            inner = ~np.isin(nodes, self.body.region.outside_nodes)
            u[node_dofs(nodes[inner])] = np.asarray(release_u, dtype=float).reshape(-1, 3)[inner].ravel()
        return u

    def hand_over(self) -> tuple[np.ndarray, np.ndarray]:
        """(u, v) at t0 of the active region's parent nodes, ``parent_nodes`` order: the child's start (the
        provider's state on those of them it has, reduced: only their rows of T q)."""
        region = self.body.region
        dofs = node_dofs(region.parent_nodes)
        u, v = self.full_u[dofs], self.full_v[dofs]  # copies (fancy indexing)
        shared = np.isin(region.parent_nodes, region.outside_nodes)
        where = node_dofs(np.flatnonzero(shared))
        rows = node_dofs(np.searchsorted(region.outside_nodes, region.parent_nodes[shared]))
        if self.basis is None:
            u[where], v[where] = self.outside_u0[rows], self.outside_v0[rows]
        else:
            T = self.basis.T[rows]
            u[where], v[where] = T @ self.outside_u0, T @ self.outside_v0
        return u, v

    # --- stepping ------------------------------------------------------------------------------
    def start(self, t0: float = 0.0):
        """Free step over the first interval."""
        self.t0 = t0
        self._predict()

    def _predict(self):
        if self.active == WHOLE:  # no region port: its outputs are empty (n = 0)
            self.u0 = self.v0 = self.f_eq0 = self.f_eq1 = np.zeros(0)
            return
        s = self.port.stepper
        self.outside_u0, self.outside_v0 = s.u.copy(), s.v.copy()  # the state at t0, before the free step
        self.u0 = self.port.values(s.u)
        self.v0 = self.port.values(s.v)
        self.f_eq0, self.f_eq1 = self.port.free_step()

    def step(self, port_force, tool_position=None, release=None, tool_force=None, tool_f_eq=None):
        """Take lambda at t0 + H (width,), correct, switch region if the tool at ``tool_position`` asks
        for it (the new child starts under ``tool_force``, the tool's force on the body), predict.
        ``tool_f_eq``: the equivalent force the tool's force was solved against (the whole body's tool port)."""
        if self.active == WHOLE:
            self.whole.complete(tool_position, self.t0, np.zeros(3) if tool_force is None else tool_force, tool_f_eq)
        else:
            self.port.correct(np.asarray(port_force, dtype=float)[: self.n])
        self.t0 += self.H
        wanted = self.region_for(tool_position)
        if wanted != self.active:
            self.switch(wanted, release, tool_force, tool_position)
        self._predict()

    def pipeline_data(self) -> dict | None:
        """What the child needs to form the next interval's region equivalent itself (docs/design.md,
        "Pipelining a Norton port"), for the interval the outputs hold for: the speculative F of the next
        one, the free port displacement at t0 + H, the force held over this interval, the active port's
        Pipeline (B1, D: one solve of n columns, once per region) and the version they belong to; None
        over no region. Costs a speculative step, which the next step then reuses
        (MeanProvider.speculate(keep=True)): with pipelining a coarse step costs one solve, as without; the
        stepper's state is kept."""
        if self.active == WHOLE:
            return None
        pipeline = self._pipeline_of(self.active, self.port)
        s = self.port.stepper
        return dict(spec=self.port.speculate(keep=True), u_free=self.port.values(s.u),
                    held=self.port.force.copy(), pipeline=pipeline, version=self.version)

    def padded(self, x) -> np.ndarray:
        out = np.zeros(self.width if np.ndim(x) == 1 else (self.width, self.width))
        if np.ndim(x) == 1:
            out[: self.n] = x
        else:
            out[: self.n, : self.n] = x
        return out

    def tool_outputs(self, tool_position) -> dict | None:
        """The tool port for [t0, t0 + H] while no child is active (free step on first call), else None."""
        if self.active != WHOLE:
            return None
        return self.whole.tool_outputs(tool_position, self.t0)

    @property
    def Z(self) -> np.ndarray:
        return np.zeros((0, 0)) if self.active == WHOLE else self.port.matrix

    @property
    def S(self) -> np.ndarray:
        """The port's spring, the outside's static stiffness at the port (N/m; docs/design.md, "The port's
        spring"), as Z changes only with the version."""
        if self.active == WHOLE or self.port.spring is None:
            return np.zeros((self.n, self.n))
        return self.port.spring

    def energy(self) -> float:
        return self.whole.energy() if self.active == WHOLE else sum(self.port.stepper.energy())

    def state(self) -> dict:
        """Everything that evolves, for save and restore."""
        common = {"t0": self.t0, "version": self.version, "active": self.active, "switches": self.switches,
                  "full_u": self.full_u.copy(), "full_v": self.full_v.copy()}
        if self.active == WHOLE:
            return common | {"whole": self.whole.state()}
        s = self.port.stepper
        arrays = dict(f_eq0=self.f_eq0, f_eq1=self.f_eq1, u0=self.u0, v0=self.v0, outside_u0=self.outside_u0,
                      outside_v0=self.outside_v0)
        return {"u": s.u.copy(), "v": s.v.copy(), "a": s.a.copy(), "arrays": {k: np.copy(v) for k, v in arrays.items()},
                "steps": s.steps, "port": self.port.saved()} | common

    def restore(self, state: dict):
        self.full_u, self.full_v = np.copy(state["full_u"]), np.copy(state["full_v"])
        if state["active"] == WHOLE:
            self._whole_body().restore(state["whole"])
            self.active, self.n = WHOLE, 0
            self.t0, self.version, self.switches = state["t0"], state["version"], state["switches"]
            self._predict()
            return
        if state["active"] != self.active:
            self.body, self.port, _ = self._port_for(state["active"])
            self.basis = self._bases.get(state["active"])
            self.active, self.n = state["active"], self.body.port_provider.size
        s = self.port.stepper
        s.u, s.v, s.a = (np.copy(state[k]) for k in ("u", "v", "a"))
        s.steps = state["steps"]
        self.port.restore(state["port"])
        for k, value in state["arrays"].items():  # the equivalent, the port's and the outside's state at t0
            setattr(self, k, np.copy(value))
        self.t0, self.version, self.switches = state["t0"], state["version"], state["switches"]
