"""Isoparametric hexahedra: Hex8, Hex20 (serendipity), Hex27 (Lagrange), Hex32 (cubic serendipity);
and tetrahedra: Tet4 (linear), Tet10 (quadratic).

Written by hand because no maintained Python library provides the 32-node cubic serendipity brick.
Each element is data: reference nodes plus the monomials that span its space. The shape functions
are the nodal basis of that space,

    N_a(xi) = sum_m P_m(xi) C[m, a],   C = V^-1,   V[b, m] = P_m(xi_b),

so N_a(xi_b) = delta_ab by construction. The serendipity spaces hold every monomial
xi^i eta^j zeta^k with i, j, k <= p and at most one exponent above 1; the Lagrange space holds all
of them. Node order follows VTK: 8 corners, then the interior points of the 12 edges (edge by edge,
from the edge's first corner), then for Hex27 the face centres (-x, +x, -y, +y, -z, +z) and the centre.
"""

from dataclasses import dataclass, field
from functools import cached_property
from itertools import product

import numpy as np

from models.errors import MeshError

CORNERS = np.array(
    [[-1, -1, -1], [1, -1, -1], [1, 1, -1], [-1, 1, -1],
     [-1, -1, 1], [1, -1, 1], [1, 1, 1], [-1, 1, 1]], dtype=float)
EDGES = ((0, 1), (1, 2), (2, 3), (3, 0), (4, 5), (5, 6), (6, 7), (7, 4), (0, 4), (1, 5), (2, 6), (3, 7))
# Faces as (axis, side), in the order -x, +x, -y, +y, -z, +z; corner loops seen from outside.
FACES = ((0, -1), (0, 1), (1, -1), (1, 1), (2, -1), (2, 1))
FACE_CORNERS = ((0, 4, 7, 3), (1, 2, 6, 5), (0, 1, 5, 4), (3, 7, 6, 2), (0, 3, 2, 1), (4, 5, 6, 7))


def _reference_nodes(order: int, lagrange: bool) -> np.ndarray:
    nodes = [c for c in CORNERS]
    for a, b in EDGES:
        for k in range(1, order):
            nodes.append(CORNERS[a] + (CORNERS[b] - CORNERS[a]) * k / order)
    if lagrange and order == 2:
        for axis, side in FACES:
            centre = np.zeros(3)
            centre[axis] = side
            nodes.append(centre)
        nodes.append(np.zeros(3))
    return np.array(nodes)


def _exponents(order: int, lagrange: bool) -> np.ndarray:
    exps = [e for e in product(range(order + 1), repeat=3) if lagrange or sum(k > 1 for k in e) <= 1]
    return np.array(exps, dtype=int)


@dataclass(frozen=True, eq=False)
class HexElement:
    """A hexahedral element type on the reference cube [-1, 1]^3.

    Attributes:
        name: "Hex8", "Hex20", "Hex27" or "Hex32".
        order: polynomial degree along an edge.
        nodes: (n_nodes, 3) reference coordinates of the nodes.
        quadrature_order: Gauss points per direction used by default for stiffness and mass.
    """

    name: str
    order: int
    lagrange: bool
    quadrature_order: int
    nodes: np.ndarray = field(init=False, repr=False)
    exponents: np.ndarray = field(init=False, repr=False)
    _coefficients: np.ndarray = field(init=False, repr=False)

    def __post_init__(self):
        nodes = _reference_nodes(self.order, self.lagrange)
        exps = _exponents(self.order, self.lagrange)
        if len(nodes) != len(exps):
            raise MeshError(f"{self.name}: {len(nodes)} nodes but {len(exps)} monomials")
        object.__setattr__(self, "nodes", nodes)
        object.__setattr__(self, "exponents", exps)
        vandermonde = self._monomials(nodes)
        object.__setattr__(self, "_coefficients", np.linalg.inv(vandermonde))
        for arr in (self.nodes, self.exponents, self._coefficients):
            arr.setflags(write=False)

    @property
    def n_nodes(self) -> int:
        return len(self.nodes)

    @property
    def n_corners(self) -> int:
        return 8

    def face_nodes(self, face: int) -> np.ndarray:
        """Local indices of the nodes on face ``face`` (0..5 in the order -x, +x, -y, +y, -z, +z)."""
        return self._face_nodes[face]

    @cached_property
    def _face_nodes(self) -> tuple:
        return tuple(np.flatnonzero(np.isclose(self.nodes[:, axis], side)) for axis, side in FACES)

    def face_polynomial(self, face: int) -> tuple[np.ndarray, np.ndarray]:
        """The shape functions restricted to face ``face`` as polynomials in its two tangent coordinates
        (the other two reference axes, in increasing order): (exponents (k, 2), B (k, n_nodes)) with
        N(xi on the face) = sum_j s^e[j, 0] t^e[j, 1] B[j]. Exact; a point search on a face then needs
        k monomials instead of the element's (models.units.contact)."""
        return self._face_polynomials[face]

    @cached_property
    def _face_polynomials(self) -> tuple:
        out = []
        for axis, side in FACES:
            tangents = [d for d in range(3) if d != axis]
            pairs = sorted({tuple(e[tangents]) for e in self.exponents})
            index = {pair: j for j, pair in enumerate(pairs)}
            A = np.zeros((len(pairs), len(self.exponents)))  # element monomial m -> face monomial j
            for m, e in enumerate(self.exponents):
                A[index[tuple(e[tangents])], m] = float(side) ** e[axis]
            exps, B = np.array(pairs, dtype=int), A @ self._coefficients
            exps.setflags(write=False)
            B.setflags(write=False)
            out.append((exps, B))
        return tuple(out)

    @property
    def face_corners(self) -> tuple:
        """Corner loops of the faces, local indices, seen from outside."""
        return FACE_CORNERS

    @property
    def n_faces(self) -> int:
        return len(self.face_corners)

    def face_frame(self, face: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(xi at the face's centre, dxi/ds, dxi/dt) of face ``face`` parametrised by its tangent reference
        coordinates (s, t), the frame oriented so that dx/ds x dx/dt points out of the element."""
        axis, side = FACES[face]
        centre = np.zeros(3)
        centre[axis] = side
        a, b = [np.eye(3)[d] for d in range(3) if d != axis]
        # (a, b) in increasing axis order: their cross product is +-e_axis; outward is side * e_axis
        if np.cross(a, b) @ (side * np.eye(3)[axis]) < 0:
            a, b = b, a
        return centre, a, b

    def in_face(self, s: float, t: float) -> bool:
        """Whether face coordinates (s, t) (those of ``face_polynomial``) lie on the face."""
        return abs(s) <= 1 + 1e-9 and abs(t) <= 1 + 1e-9

    face_start = (0.0, 0.0)  # where a point search on a face starts

    def on_face(self, xi: np.ndarray, face: int) -> np.ndarray:
        """Which reference points ``xi`` (n, 3) lie on face ``face``."""
        axis, side = FACES[face]
        return np.isclose(np.asarray(xi)[:, axis], side)

    def quadrature(self, order=None) -> tuple[np.ndarray, np.ndarray]:
        """(points (q, 3), weights (q,)) of the element's rule: Gauss-Legendre with ``order`` points
        per direction (default ``quadrature_order``)."""
        from models.fe.quadrature import gauss_legendre_hex

        return gauss_legendre_hex(order or self.quadrature_order)

    def _powers(self, xi: np.ndarray) -> np.ndarray:
        # pw[q, d, k] = xi[q, d] ** k
        return np.asarray(xi, dtype=float)[:, :, None] ** np.arange(self.order + 1)

    def _monomials(self, xi: np.ndarray) -> np.ndarray:
        pw = self._powers(np.atleast_2d(xi))
        e = self.exponents
        return pw[:, 0, e[:, 0]] * pw[:, 1, e[:, 1]] * pw[:, 2, e[:, 2]]

    def shape(self, xi: np.ndarray) -> np.ndarray:
        """Shape functions N at points ``xi`` (n_points, 3): returns (n_points, n_nodes)."""
        return self._monomials(xi) @ self._coefficients

    def shape_derivatives(self, xi: np.ndarray) -> np.ndarray:
        """dN/dxi at points ``xi`` (n_points, 3): returns (n_points, n_nodes, 3)."""
        xi = np.atleast_2d(np.asarray(xi, dtype=float))
        pw = self._powers(xi)
        k = np.arange(self.order + 1)
        dpw = np.zeros_like(pw)
        dpw[:, :, 1:] = k[1:] * pw[:, :, :-1]
        e = self.exponents
        p = [pw[:, d, e[:, d]] for d in range(3)]
        dp = [dpw[:, d, e[:, d]] for d in range(3)]
        dmono = np.stack([dp[0] * p[1] * p[2], p[0] * dp[1] * p[2], p[0] * p[1] * dp[2]], axis=-1)
        return np.einsum("qmd,ma->qad", dmono, self._coefficients)


# Tetrahedra on the reference (0,0,0), (1,0,0), (0,1,0), (0,0,1); VTK node order: the corners, then for
# Tet10 the edge midpoints of (0,1), (1,2), (2,0), (0,3), (1,3), (2,3). Their space: every monomial of
# total degree <= order, so the same nodal-basis construction serves.
TET_CORNERS = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]], dtype=float)
TET_EDGES = ((0, 1), (1, 2), (2, 0), (0, 3), (1, 3), (2, 3))
TET_FACE_CORNERS = ((0, 2, 1), (0, 1, 3), (1, 2, 3), (0, 3, 2))  # outward: z = 0, y = 0, x+y+z = 1, x = 0


@dataclass(frozen=True, eq=False)
class TetElement(HexElement):
    """A tetrahedral element type on the reference tetrahedron (Tet4: order 1, Tet10: order 2).

    ``quadrature_order``: Gauss points per direction of the collapsed (Duffy) rule used by default;
    n >= 2 points integrate polynomials of total degree 2 n - 3 exactly."""

    def __post_init__(self):
        nodes = [c for c in TET_CORNERS]
        if self.order == 2:
            nodes += [0.5 * (TET_CORNERS[a] + TET_CORNERS[b]) for a, b in TET_EDGES]
        elif self.order != 1:
            raise MeshError(f"{self.name}: tetrahedra of order {self.order} are not offered (1 or 2)")
        nodes = np.array(nodes)
        exps = np.array([e for e in product(range(self.order + 1), repeat=3) if sum(e) <= self.order], dtype=int)
        object.__setattr__(self, "nodes", nodes)
        object.__setattr__(self, "exponents", exps)
        object.__setattr__(self, "_coefficients", np.linalg.inv(self._monomials(nodes)))
        for arr in (self.nodes, self.exponents, self._coefficients):
            arr.setflags(write=False)

    @property
    def n_corners(self) -> int:
        return 4

    @property
    def face_corners(self) -> tuple:
        return TET_FACE_CORNERS

    @cached_property
    def _face_nodes(self) -> tuple:
        """Per face, its corners and the midpoints of its edges (Tet10)."""
        out = []
        for corners in TET_FACE_CORNERS:
            mids = [4 + k for k, edge in enumerate(TET_EDGES) if self.order == 2 and set(edge) <= set(corners)]
            out.append(np.array(sorted(corners) + mids, dtype=np.int64))
        return tuple(out)

    def on_face(self, xi: np.ndarray, face: int) -> np.ndarray:
        """Which reference points lie on face ``face``: the barycentric coordinate of the corner
        opposite it is zero."""
        xi = np.asarray(xi)
        bary = np.column_stack([1.0 - xi.sum(axis=1), xi])  # of corners 0, 1, 2, 3
        opposite = ({0, 1, 2, 3} - set(TET_FACE_CORNERS[face])).pop()
        return np.isclose(bary[:, opposite], 0.0, atol=1e-12)

    def face_frame(self, face: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(xi at the face's centroid, dxi/ds, dxi/dt): xi = c0 + s (c1 - c0) + t (c2 - c0) over the face's
        corners c0, c1, c2 (listed so that the frame points outward)."""
        c = TET_CORNERS[list(TET_FACE_CORNERS[face])]
        return (c[0] + c[1] + c[2]) / 3.0, c[1] - c[0], c[2] - c[0]

    def in_face(self, s: float, t: float) -> bool:
        return s >= -1e-9 and t >= -1e-9 and s + t <= 1 + 1e-9

    face_start = (1.0 / 3.0, 1.0 / 3.0)

    @cached_property
    def _face_polynomials(self) -> tuple:
        """Per face, (exponents (k, 2), B (k, n_nodes)): the shape functions on the face as polynomials of
        total degree <= order in (s, t) of ``face_frame``, solved from k points of the face (exact)."""
        exps = np.array([(i, j) for i in range(self.order + 1) for j in range(self.order + 1 - i)], dtype=int)
        st = np.array([(0, 0), (1, 0), (0, 1), (0.5, 0), (0.5, 0.5), (0, 0.5)], dtype=float)[:len(exps)]
        out = []
        for face in range(4):
            c = TET_CORNERS[list(TET_FACE_CORNERS[face])]
            xi = c[0] + st[:, :1] * (c[1] - c[0]) + st[:, 1:] * (c[2] - c[0])
            V = st[:, :1] ** exps[:, 0] * st[:, 1:] ** exps[:, 1]  # (points, k)
            B = np.linalg.solve(V, self.shape(xi))
            for arr in (exps, B):
                arr.setflags(write=False)
            out.append((exps, B))
        return tuple(out)

    def quadrature(self, order=None) -> tuple[np.ndarray, np.ndarray]:
        from models.fe.quadrature import collapsed_gauss_tet

        return collapsed_gauss_tet(order or self.quadrature_order)


Hex8 = HexElement("Hex8", order=1, lagrange=False, quadrature_order=2)
Hex20 = HexElement("Hex20", order=2, lagrange=False, quadrature_order=3)
Hex27 = HexElement("Hex27", order=2, lagrange=True, quadrature_order=3)
Hex32 = HexElement("Hex32", order=3, lagrange=False, quadrature_order=4)

ELEMENTS = {e.name: e for e in (Hex8, Hex20, Hex27, Hex32)}
Tet4 = TetElement("Tet4", order=1, lagrange=True, quadrature_order=3)  # the mass (degree 2) exactly
Tet10 = TetElement("Tet10", order=2, lagrange=True, quadrature_order=4)  # mass (degree 4) exactly
TET_ELEMENTS = {e.name: e for e in (Tet4, Tet10)}


def any_element(name) -> HexElement:
    """A hexahedron or a tetrahedron by name (a Mesh may be of either; bodies are hexahedra today)."""
    if isinstance(name, HexElement):
        return name
    if isinstance(name, str) and name in TET_ELEMENTS:
        return TET_ELEMENTS[name]
    return element_by_name(name)


def element_by_name(name: str) -> HexElement:
    """The hexahedron type called ``name``; raises MeshError listing the known ones otherwise."""
    if isinstance(name, HexElement):
        return name
    try:
        return ELEMENTS[name]
    except (KeyError, TypeError):
        raise MeshError(f"unknown element type {name!r}; known: {', '.join(ELEMENTS)}") from None
