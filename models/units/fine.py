"""The fine mesh unit: consumer of the `region` port, provider of the `tool` port at the contact point."""

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
from scipy.spatial import cKDTree

from models.coupled import CoupledBody
from models.errors import ModelError
from models.fe.elements import FACES
from models.norton import ConsumerPort, ProviderPort


def face_normal(mesh, e, f) -> np.ndarray:
    """Outward normal (3,) of face ``f`` of element ``e`` at the face centre, scaled by its area element."""
    axis, side = FACES[f]
    xi = np.zeros((1, 3))
    xi[0, axis] = side
    J = np.einsum("qaj,ai->qij", mesh.element.shape_derivatives(xi), mesh.nodes[mesh.cells[e]])[0]
    t = [d for d in range(3) if d != axis]
    n = np.cross(J[:, t[0]], J[:, t[1]])
    return -n if n @ (side * J[:, axis]) < 0 else n


def surface_normals(mesh, nodes, faces=None) -> np.ndarray:
    """Outward unit normals (len(nodes), 3) at ``nodes``, averaged over the boundary ``faces`` they touch."""
    acc = np.zeros((mesh.n_nodes, 3))
    faces = mesh.boundary_faces() if faces is None else faces
    for e, f in zip(faces.elements, faces.faces):
        acc[mesh.cells[e, mesh.element.face_nodes(f)]] += face_normal(mesh, e, f)
    out = acc[nodes]
    return out / np.linalg.norm(out, axis=1, keepdims=True)


@dataclass(frozen=True, eq=False)
class ContactPoint:
    """Where the tool touches: a point of a free-surface face (or a node), as an interpolation.

    Attributes: key (identifies the point), L (3, n_fine_dofs) so that the point's displacement is
    L u_fine, rest (3,) its undeformed position, normal (3,) the outward normal, node the nearest node.
    """

    key: tuple
    L: sp.csr_matrix
    rest: np.ndarray
    normal: np.ndarray
    node: int


def _point_on_face(mesh, e, f, xy, iterations=8):
    """Reference coordinates (3,) of the point of face f of element e above ``xy``, or None."""
    axis, side = FACES[f]
    tangents = [d for d in range(3) if d != axis]
    xi = np.zeros(3)
    xi[axis] = side
    X = mesh.nodes[mesh.cells[e]]
    for _ in range(iterations):
        x = mesh.element.shape(xi[None])[0] @ X
        J = (mesh.element.shape_derivatives(xi[None])[0].T @ X).T  # J[i, j] = dx_i / dxi_j
        step = np.linalg.solve(J[:2][:, tangents], xy - x[:2])
        xi[tangents] += step
        if np.abs(step).max() < 1e-13:
            break
    return xi if np.all(np.abs(xi[tangents]) <= 1 + 1e-9) else None


class FineUnit:
    """The child region's fine mesh between the parent (slower) and the tool (faster).

    Region inputs (from the parent, held for [t0, t0 + H]): Z (n x n), f_eq0, f_eq1, u (the parent's
    port displacement at t0), version. Tool side: the contact point is the free-surface node nearest
    the tool tip; the unit offers the tool port's Z (3 x 3) and equivalent forces over its own step h.

    The tool's equivalent forces for [t, t + h] need the parent's newest data, so they are computed
    when first asked for (``tool_outputs``), after the region inputs of time t are set: a direct
    feedthrough. ``step(t, tool_force)`` then completes the step with the tool's port force.
    """

    def __init__(self, layers, material, damping, h: float, region: int, width: int, method=None):
        self.body = CoupledBody(layers, region, material, damping)
        self.n = self.body.port_consumer.size
        if self.n > width:
            raise ModelError(f"region {region} has {self.n} port DOFs, more than the port width {width}")
        self.width, self.h, self.method = width, h, method
        self.region_in = dict(Z=np.zeros((self.n, self.n)), f_eq0=np.zeros(self.n), f_eq1=np.zeros(self.n),
                              u=np.zeros(self.n), t0=0.0, H=0.0, version=0)
        mesh = self.body.region.mesh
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
        self.tool = None
        self.contact = None
        self.tool_version = 0
        self.pending = None  # (t, f_eq0, f_eq1) of a free step taken and not yet corrected
        self.time = 0.0

    def _set_surface(self, faces):
        mesh = self.body.region.mesh
        boundary = mesh.face_nodes(faces)
        self.surface = np.intersect1d(boundary, self.body.region.interior_nodes)
        if not self.surface.size:
            raise ModelError("the child region has no free surface left to touch")
        self.normals = surface_normals(mesh, self.surface, faces)
        # faces the tool can touch from above: facing up, and not wholly on the interface or fixed
        constrained = set(self.body.region.interface_nodes.tolist()) | set(self.body.region.fixed_nodes.tolist())
        self.top_faces = []
        for e, f in zip(faces.elements, faces.faces):
            local = mesh.element.face_nodes(f)
            nodes = mesh.cells[e, local]
            if all(int(n) in constrained for n in nodes):
                continue
            normal = face_normal(mesh, e, f)
            normal /= np.linalg.norm(normal)
            if normal[2] > 0.5:
                xy = mesh.nodes[nodes][:, :2]
                self.top_faces.append((int(e), int(f), xy.min(0) - 1e-12, xy.max(0) + 1e-12, normal))

    # --- region side ---------------------------------------------------------------------------
    def set_region(self, Z, f_eq0, f_eq1, u, t0, H, version):
        """Region port inputs; only the first n entries of padded vectors are used."""
        n = self.n
        self.region_in = dict(Z=np.asarray(Z, dtype=float)[:n, :n], f_eq0=np.asarray(f_eq0, float)[:n],
                              f_eq1=np.asarray(f_eq1, float)[:n], u=np.asarray(u, float)[:n], t0=float(t0),
                              H=float(H), version=int(version))

    def _ensure_consumer(self):
        r = self.region_in
        if self.consumer is not None and r["version"] == self._built_version:
            return
        csys = self.consumer_system()
        old = self.consumer.stepper if self.consumer is not None else None
        self.consumer = ConsumerPort(csys.M, csys.C, csys.K, self.h, self.body.port_consumer, r["Z"],
                                     bc=csys.bc, method=self.method)
        if old is not None:
            s = self.consumer.stepper
            s.u, s.v, s.a, s.steps = old.u.copy(), old.v.copy(), old.a.copy(), old.steps
            s.u[s.bc.fixed] = s.v[s.bc.fixed] = s.a[s.bc.fixed] = 0.0
        self._built_version = r["version"]
        self._started_t0 = None
        force = self.tool.force if self.tool is not None else np.zeros(3)
        self.tool = None
        self._select_contact(self.contact, force)

    def consumer_system(self):
        """The child's matrices (a cutting unit returns them without the cut elements)."""
        return self.body.consumer

    def _theta(self, t_end):
        r = self.region_in
        return 1.0 if r["H"] <= 0 else min(max((t_end - r["t0"]) / r["H"], 0.0), 1.0)

    # --- hand-over and release ---------------------------------------------------------------------
    def release(self) -> tuple[np.ndarray, np.ndarray]:
        """(u, v) of the child at its region's parent nodes (``parent_nodes`` order, 3 per node)."""
        if self.consumer is None:
            n = 3 * self.parent_nodes.size
            return np.zeros(n), np.zeros(n)
        s = self.consumer.stepper
        return self._release_rows @ s.u, self._release_rows @ s.v

    def fine_displacement(self) -> np.ndarray:
        """Displacement of every fine node (n_fine_dofs,), m."""
        if self.consumer is None:
            return np.zeros(self.body.region.mesh.n_dofs)
        return self.body.consumer_prolongation @ self.consumer.stepper.u

    def take_over(self, u_parent, v_parent):
        """Start from the parent's state at the region's parent nodes (``parent_nodes`` order)."""
        self._ensure_consumer()
        parent = self.body.layers.parent
        r = self.body.region
        fields = []
        for values in (u_parent, v_parent):
            full = np.zeros((parent.n_nodes, 3))
            full[self.parent_nodes] = np.asarray(values, dtype=float).reshape(-1, 3)
            fine = r.interpolate_parent(parent, full)
            fields.append(np.concatenate([fine[r.interior_nodes].ravel(), full[r.shared_nodes].ravel()]))
        u, v = fields
        fixed = self.consumer.stepper.bc.fixed
        u[fixed], v[fixed] = 0.0, 0.0
        self.consumer.stepper.initialize(u, v, self.consumer.load(0.0))
        self.pending = None

    # --- tool side -----------------------------------------------------------------------------
    def contact_node_for(self, position) -> int:
        x = self.body.region.mesh.nodes[self.surface]
        d = np.linalg.norm((x - np.asarray(position, dtype=float))[:, :2], axis=1)
        return int(self.surface[np.argmin(d)])

    @property
    def contact_node(self):
        return None if self.contact is None else self.contact.node

    def contact_point_for(self, position) -> ContactPoint:
        """The free-surface point under the tool tip (highest face above its x, y), else the nearest node."""
        mesh = self.body.region.mesh
        xy = np.asarray(position, dtype=float)[:2]
        best = None
        for e, f, lo, hi, normal in self.top_faces:
            if np.any(xy < lo) or np.any(xy > hi):
                continue
            xi = _point_on_face(mesh, e, f, xy)
            if xi is None:
                continue
            N = mesh.element.shape(xi[None])[0]
            z = (N @ mesh.nodes[mesh.cells[e]])[2]
            if best is None or z > best[0]:
                best = (z, e, f, xi, N, normal)
        if best is None:
            node = self.contact_node_for(position)
            k = int(np.searchsorted(self.surface, node))
            L = sp.csr_matrix((np.ones(3), (np.arange(3), 3 * node + np.arange(3))), shape=(3, mesh.n_dofs))
            return ContactPoint(("node", node), L, mesh.nodes[node].copy(), self.normals[k], node)
        _, e, f, xi, N, normal = best
        local = mesh.element.face_nodes(f)
        nodes = mesh.cells[e, local]
        weights = N[local]
        rows = np.repeat(np.arange(3), nodes.size)
        cols = (3 * np.tile(nodes, 3) + rows)
        L = sp.csr_matrix((np.tile(weights, 3), (rows, cols)), shape=(3, mesh.n_dofs))
        nearest = int(nodes[np.argmax(weights)])
        return ContactPoint(("face", e, f, *np.round(xi, 12)), L, N @ mesh.nodes[mesh.cells[e]], normal, nearest)

    def _select_contact(self, point, force=None):
        if point is None:
            point = self.contact_point_for(self.body.region.mesh.nodes[self.surface[0]])
        if self.tool is not None and self.contact is not None and point.key == self.contact.key:
            return
        force = self.tool.force if force is None and self.tool is not None else force
        self.tool = ProviderPort(self.consumer.stepper, interpolation=point.L @ self.body.consumer_prolongation)
        if force is not None:
            self.tool.force = np.array(force, dtype=float)
        self.contact = point
        self.tool_version += 1

    def tool_outputs(self, tool_position, t: float) -> dict:
        """Tool port data for [t, t + h]: Z, f_eq0, f_eq1, x, normal, u, v, version (free step on first call)."""
        if self.pending is None:
            self._ensure_consumer()
            self._select_contact(self.contact_point_for(tool_position))
            s = self.consumer.stepper
            u0, v0 = self.tool.values(s.u), self.tool.values(s.v)
            r = self.region_in
            if self._started_t0 != r["t0"]:
                self.consumer.start_interval(r["f_eq0"], r["f_eq1"], r["H"] or None,
                                             r["u"] if r["H"] > 0 else None)
                self._started_t0 = r["t0"]
            f_eq0, f_eq1 = self.tool.free_step(self.consumer.load(self._theta(t + self.h)))
            self.pending = dict(t=t, f_eq0=f_eq0, f_eq1=f_eq1, u=u0, v=v0)
        x = self.contact.rest + self.pending["u"]
        return dict(Z=self.tool.matrix, f_eq0=self.pending["f_eq0"], f_eq1=self.pending["f_eq1"], x=x,
                    normal=self.contact.normal, u=self.pending["u"], v=self.pending["v"], t0=self.pending["t"],
                    H=self.h, version=self.tool_version)

    def step(self, t: float, tool_position, tool_force):
        """Complete the step [t, t + h] with the tool's port force (3,) at t + h."""
        if self.pending is None:
            self.tool_outputs(tool_position, t)
        self.tool.correct(np.asarray(tool_force, dtype=float))
        self.pending = None
        self.time = t + self.h

    def region_force(self) -> np.ndarray:
        """lambda on the region port at the current time (padded to the port width), N."""
        out = np.zeros(self.width)
        if self.consumer is not None:
            out[: self.n] = self.consumer.port_force(self._theta(self.time))
        return out

    def energy(self) -> float:
        return sum(self.consumer.energy()) if self.consumer is not None else 0.0

    def state(self) -> dict:
        """Everything that evolves, for save and restore."""
        s = self.consumer.stepper if self.consumer is not None else None
        copy = (lambda d: None if d is None else {k: np.copy(v) for k, v in d.items()})  # noqa: E731
        return dict(region_in=copy(self.region_in), pending=copy(self.pending), time=self.time,
                    stepper=None if s is None else (s.u.copy(), s.v.copy(), s.a.copy(), s.steps),
                    f_eq=None if s is None else (self.consumer.f_eq0.copy(), self.consumer.f_eq1.copy()),
                    started=self._started_t0, contact=self.contact, tool_version=self.tool_version,
                    tool_force=None if self.tool is None else self.tool.force.copy())

    def restore(self, state: dict):
        self.region_in = {k: np.copy(v) for k, v in state["region_in"].items()}
        if state["stepper"] is None:
            return
        self._ensure_consumer()
        s = self.consumer.stepper
        s.u, s.v, s.a = (np.copy(x) for x in state["stepper"][:3])
        s.steps = state["stepper"][3]
        self.consumer.f_eq0, self.consumer.f_eq1 = (np.copy(x) for x in state["f_eq"])
        self._started_t0 = state["started"]
        self.tool = None
        self._select_contact(state["contact"], state["tool_force"])
        self.tool_version = state["tool_version"]
        self.pending = None if state["pending"] is None else {k: np.copy(v) for k, v in state["pending"].items()}
        self.time = state["time"]
