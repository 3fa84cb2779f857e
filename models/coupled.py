"""Parent and child as systems, a monolithic reference, and the two-level driver (no FMI).

DOF numbering (3 per node, node-major):
- provider (parent complement): the parent's outside nodes, ``region.outside_nodes`` order;
- consumer (child): its interior fine nodes, then the shared parent nodes;
- monolithic reference: the outside nodes, then the interior fine nodes.
Fine interface nodes are eliminated through u = T u_shared; fine nodes on fixed parent faces are zero.
"""

from dataclasses import dataclass, field
from functools import cached_property
import weakref

import numpy as np
import scipy.sparse as sp

from models.errors import LoadError, ModelError
from models.fe import Dirichlet, Material, RayleighDamping, mass, stiffness
from models.multilayer import ChildRegion, MultiLayerMesh
from models.newmark import Newmark
from models.norton import REGION_SCHEME, ConsumerPort, Pipeline, ProviderPort


def node_dofs(nodes) -> np.ndarray:
    """The x, y and z DOF indices of each of ``nodes``, one after the other (3 n,)."""
    return (3 * np.asarray(nodes, dtype=np.int64)[:, None] + np.arange(3)).ravel()


def _expand(Q_nodes: sp.spmatrix) -> sp.csr_matrix:
    return sp.kron(Q_nodes, sp.eye(3), format="csr")


@dataclass
class System:
    """M, C, K (sparse, same shape), fixed DOFs, and named DOF groups of one assembled system."""

    M: sp.csr_matrix
    C: sp.csr_matrix
    K: sp.csr_matrix
    bc: Dirichlet
    groups: dict = field(default_factory=dict)
    rayleigh: tuple | None = None  # (alpha, beta) when C = alpha M + beta K
    # what its steppers build alike whatever their damping (models.newmark.Newmark's ``parts``)
    stepper_parts: dict = field(default_factory=dict, repr=False, compare=False)

    def stepper(self, dt, method=None) -> Newmark:
        return Newmark(self.M, self.C, self.K, dt, bc=self.bc, method=method, rayleigh=self.rayleigh)


_PARENT_MATRICES = weakref.WeakKeyDictionary()  # parent mesh -> {material: (K, M)}


def parent_matrices(parent, material):
    """(K, M) of every element of ``parent``, assembled on first need and kept while the mesh lives."""
    per_material = _PARENT_MATRICES.setdefault(parent, {})
    if material not in per_material:
        per_material[material] = (stiffness(parent, material), mass(parent, material))
    return per_material[material]


class CoupledBody:
    """Parent + one active child region of a multi-layer mesh, as matrices.

    Args:
        layers: the multi-layer mesh (its fixed faces are fixed here too).
        region: index of the active child region.
        material, damping: shared by parent and child.
    """

    def __init__(self, layers: MultiLayerMesh, region: int, material: Material, damping=RayleighDamping()):
        if not 0 <= region < len(layers.regions):
            raise ModelError(f"no child region {region}; there are {len(layers.regions)}")
        self.layers = layers
        self.region: ChildRegion = layers.regions[region]
        self.material = material
        self.damping = damping
        self._rayleigh = (damping.alpha, damping.beta)  # the systems' C = alpha M + beta K
        r = self.region
        self.n_outside = r.outside_nodes.size
        self.n_interior = r.interior_nodes.size
        self.n_shared = r.shared_nodes.size
        fixed_parent = layers.parent_fixed_nodes()
        self._shared_in_outside = np.searchsorted(r.outside_nodes, r.shared_nodes)
        self._interior_pos = {int(n): i for i, n in enumerate(r.interior_nodes)}

        self.fixed_outside = np.flatnonzero(np.isin(r.outside_nodes, fixed_parent))
        self._fixed_parent = fixed_parent
        # port: shared DOFs that are not fixed, in (node, component) order
        keep = ~np.isin(r.shared_nodes, fixed_parent)
        components = np.tile(np.arange(3), keep.sum())
        self.port_provider = (3 * np.repeat(self._shared_in_outside[keep], 3) + components)
        self.port_consumer = (3 * np.repeat(self.n_interior + np.flatnonzero(keep), 3) + components)

    @cached_property
    def provider(self) -> System:
        """The parent without the region (K*, M*, C*) on its outside nodes; fixed faces fixed."""
        r, parent = self.region, self.layers.parent
        odofs = node_dofs(r.outside_nodes)
        # the whole parent's matrices (assembled once per mesh and material) less the region's elements:
        # one small assembly per region instead of the parent's (measured on the organ sample, 66 regions
        # of a 1,096-cell Tet10 parent: 0.33 s per region before)
        K_all, M_all = parent_matrices(parent, self.material)
        K_region, M_region = self.region_matrices
        Kp = (K_all - K_region)[odofs][:, odofs]
        Mp = (M_all - M_region)[odofs][:, odofs]
        return System(Mp, self.damping.matrix(Mp, Kp), Kp,
                      Dirichlet(3 * self.n_outside, node_dofs(self.fixed_outside)), rayleigh=self._rayleigh)

    @cached_property
    def region_matrices(self):
        """(K, M) of the region's parent elements alone, on every parent DOF."""
        parent, elements = self.layers.parent, self.region.elements
        return stiffness(parent, self.material, elements=elements), mass(parent, self.material, elements=elements)

    @cached_property
    def fine_matrices(self):
        """(M, K) of the whole fine mesh, before the trace elimination."""
        mesh = self.region.mesh
        return mass(mesh, self.material), stiffness(mesh, self.material)

    @cached_property
    def consumer_prolongation(self) -> sp.csr_matrix:
        """Fine DOFs from the consumer's [interior | shared] DOFs."""
        return self._fine_prolongation(interior_offset=0,
                                       shared_columns=self.n_interior + np.arange(self.n_shared),
                                       n_columns=self.n_interior + self.n_shared)

    @cached_property
    def consumer(self) -> System:
        """The child on [interior fine nodes | shared nodes]; fixed shared nodes stay fixed."""
        return self.consumer_without(())

    def consumer_without(self, removed_elements) -> System:
        """The child with some fine elements cut away; interior nodes no element uses any more are fixed."""
        mesh = self.region.mesh
        removed = np.asarray(removed_elements, dtype=np.int64)
        if removed.size:
            keep = np.setdiff1d(np.arange(mesh.n_elements), removed)
            Mf, Kf = mass(mesh, self.material, elements=keep), stiffness(mesh, self.material, elements=keep)
        else:
            keep = np.arange(mesh.n_elements)
            Mf, Kf = self.fine_matrices
        Q = self.consumer_prolongation
        Kc, Mc = (Q.T @ Kf @ Q).tocsr(), (Q.T @ Mf @ Q).tocsr()
        fixed_shared = np.flatnonzero(np.isin(self.region.shared_nodes, self._fixed_parent))
        orphans = np.flatnonzero(~np.isin(self.region.interior_nodes, np.unique(mesh.cells[keep])))
        fixed = np.concatenate([node_dofs(orphans), node_dofs(self.n_interior + fixed_shared)])
        return System(Mc, self.damping.matrix(Mc, Kc).tocsr(), Kc, Dirichlet(Kc.shape[0], fixed), rayleigh=self._rayleigh)

    @cached_property
    def monolithic_prolongation(self) -> sp.csr_matrix:
        return self._fine_prolongation(interior_offset=self.n_outside, shared_columns=self._shared_in_outside,
                                       n_columns=self.n_outside + self.n_interior)

    @cached_property
    def monolithic(self) -> System:
        """Parent outside the region and the child's fine mesh as one system: the reference."""
        Mf, Kf = self.fine_matrices
        Q = self.monolithic_prolongation
        Kp, Mp = self.provider.K, self.provider.M
        pad = sp.csr_matrix((3 * self.n_interior, 3 * self.n_interior))
        Km = sp.csr_matrix(Q.T @ Kf @ Q + sp.block_diag((Kp, pad)))
        Mm = sp.csr_matrix(Q.T @ Mf @ Q + sp.block_diag((Mp, pad)))
        return System(Mm, self.damping.matrix(Mm, Km).tocsr(), Km,
                      Dirichlet(Km.shape[0], node_dofs(self.fixed_outside)), rayleigh=self._rayleigh)

    def _fine_prolongation(self, interior_offset, shared_columns, n_columns) -> sp.csr_matrix:
        """Fine DOFs from a system's DOFs: interior nodes copied, interface nodes through T."""
        r = self.region
        rows = [r.interior_nodes]
        cols = [interior_offset + np.arange(self.n_interior)]
        vals = [np.ones(self.n_interior)]
        T = r.trace.tocoo()
        rows.append(r.interface_nodes[T.row])
        cols.append(np.asarray(shared_columns)[T.col])
        vals.append(T.data)
        Q = sp.csr_matrix((np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))),
                          shape=(r.mesh.n_nodes, n_columns))
        return _expand(Q)

    # --- locating the load point -------------------------------------------------------------
    def surface_node_nearest(self, point) -> int:
        """Fine node on the child's free surface (an interior node) nearest ``point`` (3,)."""
        r = self.region
        boundary = r.mesh.face_nodes(r.mesh.boundary_faces())
        candidates = np.intersect1d(boundary, r.interior_nodes)
        if not candidates.size:
            raise LoadError("the child region has no free surface to load")
        d = np.linalg.norm(r.mesh.nodes[candidates] - np.asarray(point, dtype=float), axis=1)
        return int(candidates[np.argmin(d)])

    def consumer_dof(self, fine_node: int, component: int) -> int:
        return 3 * self._interior_pos[int(fine_node)] + component

    def monolithic_dof(self, fine_node: int, component: int) -> int:
        return 3 * (self.n_outside + self._interior_pos[int(fine_node)]) + component


def _with_fixed(system: System, extra_dofs) -> Dirichlet:
    extra = np.atleast_1d(np.asarray(extra_dofs, dtype=np.int64))
    return Dirichlet(system.bc.n_dofs, np.concatenate([system.bc.fixed, extra]))


def _residual(stepper: Newmark, dof: int) -> float:
    """(M a + C v + K u) at ``dof``: the force needed there, N."""
    return float(sum((A[[dof]] @ x)[0] for A, x in ((stepper.M, stepper.a), (stepper.C, stepper.v),
                                                      (stepper.K, stepper.u))))


@dataclass
class Load:
    """What is done to the child's surface node ``node`` along ``component``.

    Either a prescribed displacement ``displacement(t)`` (m) or a force ``force(t)`` (N).
    """

    node: int
    component: int = 2
    displacement: object = None
    force: object = None

    def __post_init__(self):
        if (self.displacement is None) == (self.force is None):
            raise LoadError("a load is either a prescribed displacement or a force, not both or neither")


def smooth_indentation(depth: float, frequency: float = 1.0):
    """Indentation u(t) = -depth (1 - cos 2 pi f t) / 2, m."""
    return lambda t: -depth * 0.5 * (1.0 - np.cos(2.0 * np.pi * frequency * t))


def half_sine_pulse(amplitude: float, duration: float):
    """Force pulse amplitude * sin(pi t / duration) for t < duration, then zero, N."""
    return lambda t: amplitude * np.sin(np.pi * t / duration) if t < duration else 0.0


class Record(dict):
    """Time series of a run, one array per key (time, load_u, load_f, energy, port_u_provider, ...)."""

    def finish(self):
        for k in list(self):
            self[k] = np.asarray(self[k])
        return self


class Monolithic:
    """The reference: parent outside the region plus the child's fine mesh, one system, one step."""

    def __init__(self, body: CoupledBody, dt: float, load: Load, method=None):
        self.body = body
        self.load = load
        self.dof = body.monolithic_dof(load.node, load.component)
        sys_ = body.monolithic
        bc = _with_fixed(sys_, self.dof) if load.displacement is not None else sys_.bc
        self.system = System(sys_.M, sys_.C, sys_.K, bc, rayleigh=sys_.rayleigh)
        self.stepper = self.system.stepper(dt, method)
        self._fixed_pos = np.searchsorted(bc.fixed, self.dof)

    def step(self):
        s, load = self.stepper, self.load
        t = s.time + s.dt
        f = np.zeros(s.n_dofs)
        u_fixed = None
        if load.displacement is not None:
            u_fixed = np.zeros(s.bc.fixed.size)
            u_fixed[self._fixed_pos] = load.displacement(t)
        else:
            f[self.dof] = load.force(t)
        s.step(f, u_fixed)
        self._f = f

    def load_force(self) -> float:
        """Force the load exerts on the body at the load DOF, N (the reaction for an indentation)."""
        s = self.stepper
        if self.load.force is not None:
            return float(self._f[self.dof])
        return _residual(s, self.dof)

    def energy(self) -> float:
        return sum(self.stepper.energy())

    def port_displacement(self) -> np.ndarray:
        return self.stepper.u[self.body.port_provider]

    def run(self, n_steps: int, every: int = 1) -> Record:
        rec = Record(time=[], load_u=[], load_f=[], energy=[])
        for i in range(1, n_steps + 1):
            self.step()
            if i % every == 0:
                rec["time"].append(self.stepper.time)
                rec["load_u"].append(self.stepper.u[self.dof])
                rec["load_f"].append(self.load_force())
                rec["energy"].append(self.energy())
        return rec.finish()


class TwoLevel:
    """Parent (provider, step H = m h) and child (consumer, step h) coupled through a Norton port.

    Args:
        body: the coupled body.
        h: child step, s; m: steps of the child per parent step.
        load: applied to the child.
        mode: "dynamic" (default), "static-diagonal" (the paper's) or "static-schur".
        drift_gain: the "end" scheme's interface drift correction (see ConsumerPort); 0 switches it off.
        scheme: the dynamic coupling's "mean" (the default, models.norton.REGION_SCHEME) or "end" scheme.
        spring: the mean scheme's port spring (the parent's static stiffness at the port; docs/design.md,
            "The port's spring"); False: the damper alone, the scheme as it was before issue 21.
        trend: beside the spring, the rest of the equivalent force follows the line of its change since the
            interval before (docs/design.md, "The rest's trend"); False: flat, as the spring first had it.
        pipelined: the consumer forms each interval's equivalent itself from what the provider
            published during the interval before (models.norton.Pipeline), as it will when the two run
            concurrently; the provider still steps and corrects, and ``pipeline_mismatch`` is the largest
            difference between what the consumer formed and what the provider's own steps give.
    """

    def __init__(self, body: CoupledBody, h: float, m: int, load: Load, mode="dynamic", method=None,
                 drift_gain: float | None = None, pipelined: bool = False, scheme: str = REGION_SCHEME,
                 spring: bool = True, trend: bool = True):
        if int(m) != m or m < 1:
            raise ModelError(f"the rate ratio m must be a positive integer, got {m!r}")
        self.body, self.h, self.m, self.load = body, h, int(m), load
        self.provider = ProviderPort(body.provider.stepper(self.m * h, method), body.port_provider, mode,
                                     scheme=scheme, spring=None if spring else False)
        self.dof = body.consumer_dof(load.node, load.component)
        csys = body.consumer
        bc = _with_fixed(csys, self.dof) if load.displacement is not None else csys.bc
        self.consumer = ConsumerPort(csys.M, csys.C, csys.K, h, body.port_consumer, self.provider.matrix,
                                     mode, bc=bc, method=method, drift_gain=drift_gain, rayleigh=csys.rayleigh,
                                     scheme=scheme, spring=self.provider.spring, H=self.m * h,
                                     trend=trend)
        self._fixed_pos = np.searchsorted(bc.fixed, self.dof)
        self.intervals = 0
        self.pipeline = Pipeline(*self.provider.pipeline_matrices(), self.provider.scheme) if pipelined else None
        self.pipeline_mismatch = 0.0
        self._next = None  # pipelined: (f_eq0, f_eq1, provider port displacement) the consumer formed

    @property
    def time(self) -> float:
        return self.intervals * self.m * self.h

    def interval(self):
        """One coarse interval: provider free step, m consumer steps, port force back, correction."""
        P = self.provider
        if self._next is None:  # sequential, or the first pipelined interval
            u_port = P.stepper.u[P.port]  # before the free step: u(t_n)
            f_eq0, f_eq1 = P.free_step()
        else:  # the consumer formed this interval's data; the provider's own free step must agree with it
            u_start = P.stepper.u[P.port].copy()
            steps = P.free_step()
            f_eq0, f_eq1, u_port = self._next
            self.pipeline_mismatch = max(self.pipeline_mismatch, *(
                float(np.abs(a - b).max()) for a, b in zip(self._next, (*steps, u_start))))
        if self.pipeline is not None:  # what the provider publishes while the consumer steps
            held, u_free, f_spec = P.force.copy(), P.stepper.u[P.port].copy(), P.speculate()
        self.consumer.start_interval(f_eq0, f_eq1, self.m * self.h, u_port)
        t0 = self.time
        s = self.consumer.stepper
        for k in range(1, self.m + 1):
            f = np.zeros(s.n_dofs)
            u_fixed = None
            t = t0 + k * self.h
            if self.load.displacement is not None:
                u_fixed = np.zeros(s.bc.fixed.size)
                u_fixed[self._fixed_pos] = self.load.displacement(t)
            else:
                f[self.dof] = self.load.force(t)
            self._f = f
            self.consumer.step(k / self.m, f, u_fixed)
        port_force = self.consumer.port_force()
        P.correct(port_force)
        if self.pipeline is not None:
            self._next = self.pipeline.next_interval((f_eq0, f_eq1), f_spec, u_free, held, port_force)
        self.intervals += 1

    def load_force(self) -> float:
        s = self.consumer.stepper
        if self.load.force is not None:
            return float(self._f[self.dof])
        return _residual(s, self.dof)  # not a port DOF, so the port matrix does not enter this row

    def energy(self) -> float:
        """Total (kinetic + strain) energy of parent and child, J, at a coarse point."""
        return sum(self.provider.stepper.energy()) + sum(self.consumer.energy())

    def port_displacements(self) -> tuple[np.ndarray, np.ndarray]:
        """(provider side, consumer side) displacements of the port DOFs, m."""
        return (self.provider.stepper.u[self.body.port_provider],
                self.consumer.stepper.u[self.body.port_consumer])

    def run(self, n_intervals: int) -> Record:
        rec = Record(time=[], load_u=[], load_f=[], energy=[], drift=[])
        for _ in range(n_intervals):
            self.interval()
            up, uc = self.port_displacements()
            rec["time"].append(self.time)
            rec["load_u"].append(self.consumer.stepper.u[self.dof])
            rec["load_f"].append(self.load_force())
            rec["energy"].append(self.energy())
            rec["drift"].append(np.abs(up - uc).max())
        return rec.finish()


def static_solutions(body: CoupledBody, node: int, component: int = 2, force=None, displacement=None):
    """Static response to a force or a prescribed displacement at a child surface node, two ways.

    Returns (coupled, monolithic), both in the monolithic DOF numbering: the coupled one solves the
    child against the parent's static Schur complement at the port, then the parent under the port
    force; the monolithic one solves the joined system.
    """
    from models.fe import solve_static

    if (force is None) == (displacement is None):
        raise LoadError("give either a force or a displacement")
    psys, csys, msys = body.provider, body.consumer, body.monolithic
    provider = ProviderPort(psys.stepper(1.0), body.port_provider, "static-schur")
    S = provider.matrix
    n_c = csys.K.shape[0]
    L = sp.csr_matrix((np.ones(body.port_consumer.size), (body.port_consumer, np.arange(body.port_consumer.size))),
                      shape=(n_c, body.port_consumer.size))
    Kc = csys.K + L @ sp.csr_matrix(S) @ L.T
    dof_c, dof_m = body.consumer_dof(node, component), body.monolithic_dof(node, component)

    def solve(K, system, dof):
        f = np.zeros(K.shape[0])
        if force is not None:
            f[dof] = force
            return solve_static(K, f, system.bc)
        bc = _with_fixed(system, dof)
        u_fixed = np.zeros(bc.fixed.size)
        u_fixed[np.searchsorted(bc.fixed, dof)] = displacement
        return solve_static(K, f, bc, u_fixed=u_fixed)

    u_c = solve(Kc, csys, dof_c)
    port_force = S @ u_c[body.port_consumer]
    f_p = np.zeros(psys.K.shape[0])
    f_p[body.port_provider] = port_force
    u_p = solve_static(psys.K, f_p, psys.bc)
    coupled = np.concatenate([u_p, u_c[: 3 * body.n_interior]])
    return coupled, solve(msys.K, msys, dof_m)
