"""Where a tool touches a fine mesh: free-surface faces, contact points on them, outward normals."""

from dataclasses import dataclass

import numpy as np

import ports
import scipy.sparse as sp

from models.errors import ModelError
from models.linalg import FactoredInterpolation
from models.norton import EndProvider


def face_normal(mesh, e, f) -> np.ndarray:
    """Outward normal (3,) of face ``f`` of element ``e`` at the face centre, scaled by its area element
    (a brick's quadrilateral or a tetrahedron's triangle: the element's face frame)."""
    centre, ds, dt = mesh.element.face_frame(f)
    J = np.einsum("qaj,ai->qij", mesh.element.shape_derivatives(centre[None]), mesh.nodes[mesh.cells[e]])[0]
    return np.cross(J @ ds, J @ dt)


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

    Attributes: key (identifies the point), rest (3,) its undeformed position, normal (3,) the outward
    normal, node the nearest node, support (the face, ("face", e, f), or ("node", n)), nodes and
    weights: the point's displacement is sum_k weights[k] u[nodes[k]]; n_dofs: the mesh's DOF count.
    """

    key: tuple
    rest: np.ndarray
    normal: np.ndarray
    node: int
    support: tuple
    nodes: np.ndarray
    weights: np.ndarray
    n_dofs: int

    @property
    def spread(self) -> np.ndarray:
        """(3 len(nodes), 3): the point's 3 components from the nodes' DOFs (node-major)."""
        S = np.zeros((3 * self.nodes.size, 3))
        for d in range(3):
            S[d::3, d] = self.weights
        return S

    @property
    def L(self) -> sp.csr_matrix:
        """(3, n_dofs) with L u = the point's displacement."""
        rows = np.repeat(np.arange(3), self.nodes.size)
        cols = 3 * np.tile(self.nodes, 3) + rows
        return sp.csr_matrix((np.tile(self.weights, 3), (rows, cols)), shape=(3, self.n_dofs))


class _FacePatch:
    """One top face as polynomials in its two tangent reference coordinates (s, t): the rest position
    x(s, t) = m(s, t) @ G and the face nodes' weights m(s, t) @ W, m the face's monomials
    (HexElement.face_polynomial). Exact for curved faces; a point search evaluates k <= 16 monomials,
    on Python floats (numpy's per-call cost on arrays of 16 was most of a sliding tool's search)."""

    def __init__(self, mesh, e, f):
        exps, B = mesh.element.face_polynomial(f)
        local = mesh.element.face_nodes(f)
        self.nodes = mesh.cells[e, local]
        self.G = B @ mesh.nodes[mesh.cells[e]]  # (k, 3)
        self.W = B[:, local]  # (k, n_face_nodes)
        self.order = mesh.element.order
        self.inside, self.start = mesh.element.in_face, mesh.element.face_start  # quadrilateral or triangle
        self._exps = [(int(i), int(j)) for i, j in exps]
        self._terms = [(i, j, gx, gy) for (i, j), (gx, gy) in zip(self._exps, self.G[:, :2].tolist())]
        self.tolerance = 1e-13 * np.ptp(mesh.nodes[self.nodes], axis=0).max()

    def _powers(self, x):
        out = [1.0]
        for _ in range(self.order):
            out.append(out[-1] * x)
        return out

    def monomials(self, st) -> np.ndarray:
        ps, pt = self._powers(st[0]), self._powers(st[1])
        return np.array([ps[i] * pt[j] for i, j in self._exps])

    def point_above(self, xy, start=None, iterations=8):
        """((s, t), monomials, rest position (3,)) of the face's point above ``xy``, or None (Newton from
        ``start``: the last point of a sliding tool). Each pass finds the point and its monomials first
        and the derivatives only when it has not converged: a sliding tool's point converges in one
        Newton step, and the pass that confirms it needs no derivatives."""
        x, y = float(xy[0]), float(xy[1])
        s, t = self.start if start is None else (float(start[0]), float(start[1]))
        terms, monomials = self._terms, None
        for _ in range(iterations):
            ps, pt = self._powers(s), self._powers(t)
            px = py = 0.0  # the point
            monomials = []
            for i, j, gx, gy in terms:
                m = ps[i] * pt[j]
                monomials.append(m)
                px += m * gx
                py += m * gy
            rx, ry = x - px, y - py
            if max(abs(rx), abs(ry)) <= self.tolerance:
                break
            monomials = None  # (s, t) moves on
            xs = xt = ys = yt = 0.0  # the point's derivatives along s and t
            for i, j, gx, gy in terms:
                if i:
                    ms = i * ps[i - 1] * pt[j]
                    xs += ms * gx
                    ys += ms * gy
                if j:
                    mt = j * ps[i] * pt[j - 1]
                    xt += mt * gx
                    yt += mt * gy
            det = xs * yt - xt * ys
            s += (yt * rx - xt * ry) / det
            t += (xs * ry - ys * rx) / det
        if not self.inside(s, t):
            return None
        m = self.monomials((s, t)) if monomials is None else np.array(monomials)
        return (s, t), m, m @ self.G


class ToolSurface:
    """The faces of ``mesh`` a tool can touch from above, and the contact point under a tool tip.

    Args:
        mesh: the fine mesh; faces: its boundary faces (a FaceSet); free_nodes: nodes that may be
        touched (not on an interface or a fixed face); constrained_nodes: a face wholly on these is not
        touchable.
    """

    def __init__(self, mesh, faces, free_nodes, constrained_nodes):
        self.mesh = mesh
        self.surface = np.intersect1d(mesh.face_nodes(faces), free_nodes)
        if not self.surface.size:
            raise ModelError("the child region has no free surface left to touch")
        self.normals = surface_normals(mesh, self.surface, faces)
        constrained = set(np.asarray(constrained_nodes).tolist())
        self.top_faces, lo, hi = [], [], []  # (element, face, outward unit normal, patch); x, y bounds of each
        self._last = None  # (index into top_faces, xi) of the last point found: a sliding tool stays a while
        for e, f in zip(faces.elements, faces.faces):
            nodes = mesh.cells[e, mesh.element.face_nodes(f)]
            if all(int(n) in constrained for n in nodes):
                continue
            normal = face_normal(mesh, e, f)
            normal /= np.linalg.norm(normal)
            if normal[2] > 0.5:
                xy = mesh.nodes[nodes][:, :2]
                self.top_faces.append((int(e), int(f), normal, _FacePatch(mesh, e, f)))
                lo.append(xy.min(0) - 1e-12)
                hi.append(xy.max(0) + 1e-12)
        self._lo, self._hi = np.array(lo).reshape(-1, 2), np.array(hi).reshape(-1, 2)
        self._bounds = [(*a, *b) for a, b in zip(self._lo.tolist(), self._hi.tolist())]  # for the last face

    def nearest_node(self, position) -> int:
        """The touchable surface node nearest the tool tip in x, y."""
        x = self.mesh.nodes[self.surface]
        d = np.linalg.norm((x - np.asarray(position, dtype=float))[:, :2], axis=1)
        return int(self.surface[np.argmin(d)])

    def _on_face(self, k, xy, start=None):
        """(z, k, (s, t), monomials, rest position) of the point of top face k above ``xy``, or None."""
        hit = self.top_faces[k][3].point_above(xy, start)
        return None if hit is None else (hit[2][2], k, *hit)

    def point_for(self, position) -> ContactPoint:
        """The free-surface point under the tool tip (highest face above its x, y), else the nearest node."""
        mesh = self.mesh
        xy = np.asarray(position, dtype=float)[:2]
        best = None
        if self._last is not None:
            k, st = self._last
            x0, y0, x1, y1 = self._bounds[k]
            if x0 <= xy[0] <= x1 and y0 <= xy[1] <= y1:
                best = self._on_face(k, xy, start=st)  # the top of a block: one face above a point
        if best is None:
            candidates = np.flatnonzero(np.all((xy >= self._lo) & (xy <= self._hi), axis=1))
            found = [hit for hit in (self._on_face(k, xy) for k in candidates) if hit is not None]
            best = max(found, key=lambda hit: hit[0]) if found else None
        if best is None:
            node = self.nearest_node(position)
            k = int(np.searchsorted(self.surface, node))
            return ContactPoint(("node", node), mesh.nodes[node].copy(), self.normals[k], node, ("node", node),
                                np.array([node]), np.ones(1), mesh.n_dofs)
        _, k, st, m, rest = best
        self._last = (k, st)
        e, f, normal, patch = self.top_faces[k]
        weights = m @ patch.W
        nearest = int(patch.nodes[weights.argmax()])
        return ContactPoint(("face", e, f, round(st[0], 12), round(st[1], 12)), rest, normal,
                            nearest, ("face", e, f), patch.nodes, weights, mesh.n_dofs)


class ToolPort:
    """The tool port of a body: a Norton provider at the contact point under the tool tip.

    Args:
        prolongation: fine-mesh DOFs from the stepper's DOFs (n_fine_dofs, n_dofs).
        touch: the ToolSurface (replaced when the surface changes, as after a cut).

    ``outputs`` takes the free step of [t, t + h] on first call (a direct feedthrough of the tool
    position and whatever the body's load depends on); ``complete`` corrects it with the tool's force.
    """

    def __init__(self, prolongation, touch: ToolSurface):
        self.prolongation, self.touch = prolongation, touch
        self.port = None  # EndProvider
        self._responses = (None, {})  # (stepper, support -> M~^-1 of the support's node rows)
        self.contact: ContactPoint | None = None
        self.version = 0
        self.pending = None  # the free step taken and not yet corrected

    @property
    def force(self) -> np.ndarray:
        return np.zeros(3) if self.port is None else self.port.force

    def attach(self, stepper, point=None, force=None):
        """Provide at ``point`` (default: the current contact, else the first surface node) on ``stepper``;
        a new point or stepper makes a new port (version + 1) that keeps the last force."""
        if point is None:
            point = self.contact or self.touch.point_for(self.touch.mesh.nodes[self.touch.surface[0]])
        if self.port is not None and self.port.stepper is stepper and point.key == self.contact.key:
            return
        force = self.force if force is None else force
        rows, response, gram = self._face(stepper, point)
        S = point.spread
        if self.port is not None and self.port.stepper is stepper:
            self.port.move(rows.with_weights(S), response @ S, S.T @ gram @ S)  # a point further on
        else:
            self.port = EndProvider(stepper, interpolation=rows.with_weights(S), response=response @ S,
                                    gram=S.T @ gram @ S)
        self.port.force = np.array(force, dtype=float)
        self.contact = point
        self.version += 1

    def _face(self, stepper, point):
        """(P, R, G) of the point's face (or node): P the prolongation rows of its nodes' DOFs (as a
        FactoredInterpolation without weights), R = M~^-1 P^T on the free DOFs, G = P R. Solved once
        per face and stepper: a sliding tool's point moves every step, its face seldom; the point's L
        is S^T P for its weights S."""
        if self._responses[0] is not stepper:
            self._responses = (stepper, {})
        cache = self._responses[1]
        if point.support not in cache:
            dofs = (3 * np.asarray(point.nodes)[:, None] + np.arange(3)).ravel()
            rows = sp.csr_matrix(self.prolongation[dofs])
            free_rows = rows[:, stepper.bc.free]
            response = stepper.factor.solve(free_rows.T.toarray())  # (n_free, 3 n_nodes)
            cache[point.support] = (FactoredInterpolation(np.eye(len(dofs)), rows), response, free_rows @ response)
        return cache[point.support]

    def outputs(self, stepper, position, t: float, h: float, load) -> dict:
        """Z, f_eq0, f_eq1, x, normal, u, v, t0, H, version for [t, t + h]; ``load()`` gives the body's
        other loads at t + h (called only for the free step)."""
        if self.pending is None:
            self.attach(stepper, self.touch.point_for(position))
            u0, v0 = self.port.values(stepper.u), self.port.values(stepper.v)
            self._before = (stepper, stepper.u.copy(), stepper.v.copy(), stepper.a.copy(), stepper.steps,
                            self.port.force.copy())
            f_eq0, f_eq1 = self.port.free_step(load(), state=v0)
            self.pending = dict(t=t, f_eq0=f_eq0, f_eq1=f_eq1, u=u0, v=v0)
        p = self.pending
        return dict(Z=self.port.matrix, f_eq0=p[ports.F_EQ0], f_eq1=p[ports.F_EQ1], x=self.contact.rest + p["u"],
                    normal=self.contact.normal, u=p["u"], v=p["v"], t0=p["t"], H=h, version=self.version)

    def committed(self) -> tuple[np.ndarray, np.ndarray]:
        """(u, v) of the body before the pending free step."""
        return self._before[1], self._before[2]

    def discard(self):
        """Undo the free step of ``outputs`` (its inputs changed before the step was completed)."""
        if self.pending is None:
            return
        stepper, u, v, a, steps, force = self._before
        stepper.u, stepper.v, stepper.a, stepper.steps = u, v, a, steps
        self.port.force = force
        self.pending = None

    def complete(self, force, f_eq_used=None):
        """End the step with the tool's force on the body at t + h (3,). ``f_eq_used``: the equivalent
        force the tool's force was solved against (the consumer's tool.f_eq; None or not finite: not known).
        """
        f_eq1 = None if self.pending is None else self.pending[ports.F_EQ1]
        self.port.correct(held_correction(force, f_eq1, f_eq_used))
        self.pending = None

    def state(self) -> dict:
        before = None if self.pending is None else tuple(np.copy(x) for x in self._before[1:])
        return dict(contact=self.contact, version=self.version, force=None if self.port is None else self.force.copy(),
                    pending=None if self.pending is None else {k: np.copy(v) for k, v in self.pending.items()},
                    before=before)

    def restore(self, state: dict, stepper):
        self.port = None
        self.attach(stepper, state["contact"], state["force"])
        self.version = state["version"]
        self.pending = None if state["pending"] is None else {k: np.copy(v) for k, v in state["pending"].items()}
        if state["before"] is not None:
            self._before = (stepper, *(np.copy(x) for x in state["before"]))


def held_correction(force, f_eq1, f_eq_used) -> np.ndarray:
    """The port force a provider takes from a consumer that may have solved it against an older
    equivalent than the one offered for the interval (a device on the wall clock whose data came late).

    The consumer's force lambda and its port velocity v obey lambda = f_eq_used + Z v. The provider's end
    velocity is v_P = v_free + Z^-1 (lambda_P - lambda_n), and f_eq1 = lambda_n - Z v_free. Taking the
    consumer's lambda + Z v as an incoming wave, lambda_P + Z v_P = lambda + Z v, gives
    lambda_P = lambda + (f_eq1 - f_eq_used) / 2. With the newest equivalent used, f_eq_used = f_eq1 and
    lambda_P = lambda: the scheme as it is. Applied only while the consumer pushes (lambda not zero):
    nothing touches the body otherwise. Measured on the undamped paper's body, the device's data 1 to 200
    fine intervals late: with it (and the device's LATE_BLEND) the energy stays within 3% of the prompt
    run's; without it, it grew 10^4 to 10^5 times (tests/test_realtime_loop.py, docs/design.md)."""
    force = np.asarray(force, dtype=float)
    if f_eq1 is None or f_eq_used is None or not np.any(force):
        return force
    used = np.asarray(f_eq_used, dtype=float)
    if not np.all(np.isfinite(used)):
        return force
    return force + 0.5 * (np.asarray(f_eq1, dtype=float) - used)


def region_surface(region, faces=None) -> ToolSurface:
    """The touchable surface of a child region's mesh: its free nodes, faces not wholly on the
    interface or a fixed face (``faces``: the boundary faces, default the intact mesh's)."""
    mesh = region.mesh
    faces = mesh.boundary_faces() if faces is None else faces
    return ToolSurface(mesh, faces, region.interior_nodes, np.union1d(region.interface_nodes, region.fixed_nodes))


class DeviceWatch:
    """What a body's unit can see of a device breaking the tool port's rules, from the inputs it is given
    (docs/ports.md): a force that pulls the body (tool.f along the body's outward normal; a tool pushes in),
    and a tip that has not moved from where it started while the device has been pushing for
    ``frozen_after`` s (the body picks its contact point, and the coarse mesh its region, from the tip).
    ``see`` returns each message once, for the unit's log; nothing is changed."""

    def __init__(self, frozen_after: float = 0.2):
        self.frozen_after = float(frozen_after)
        self._first = None  # the tip at the first step
        self._moved = False  # the tip has left it: nothing more to watch there
        self._pushing = 0.0  # s pushed with the tip where it started
        self._said = set()

    def see(self, t: float, h: float, force, position, normal) -> list[str]:
        force, position = np.asarray(force, dtype=float), np.asarray(position, dtype=float)
        out = []
        if self._first is None:
            self._first = position.copy()
        size = float(np.linalg.norm(force))
        if size > 1e-9 and "sign" not in self._said:
            along = float(force @ np.asarray(normal, dtype=float))
            if along > 0.5 * size:
                self._said.add("sign")
                out.append(f"at t = {t:g} s the device's tool.f ({size * 1e3:.3g} mN) points out of the body, along its "
                           "outward normal: the force of a tool on the body pushes in, so its sign is likely wrong "
                           "(docs/ports.md, 'Signs')")
        if not self._moved and "frozen" not in self._said:
            if not np.array_equal(position, self._first):
                self._moved = True
            elif size > 1e-9:
                self._pushing += h
                if self._pushing >= self.frozen_after - 1e-12:
                    self._said.add("frozen")
                    out.append(f"by t = {t + h:g} s the device has pushed for {self._pushing:g} s with tool.position "
                               "where it started: the body picks its contact point and region from it, so the device "
                               "must publish its tip as it moves (docs/ports.md, 'The quantities')")
        return out
