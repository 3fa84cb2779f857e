"""Multi-layer mesh: a coarse parent mesh and child regions refined into fine meshes.

Written by hand: no library builds a fine mesh inside a coarse one's isoparametric map with the trace
constraint between them. For a child region (a set of parent elements):

- its fine mesh subdivides each parent element n x n x n *in the parent element's own map* (a
  tetrahedron: into eight, n = 2), so curved parent elements give curved children, and merges the
  nodes that coincide;
- its **shared nodes** are the parent nodes of the region that elements outside it also use;
- the fine nodes on the interface Gamma (parent faces between the region and the rest) follow the
  parent's face interpolation of the shared nodes: u_fine = T u_shared (T is scalar, per component);
- the **parent complement** (K*, M*, C*) is the parent without the region's elements, on the nodes
  the outside elements use.
"""

import numpy as np
import scipy.sparse as sp
from scipy.spatial import cKDTree

from models.errors import MeshError
from models.fe import FaceSet, Mesh, any_element
from models.fe.elements import TET_CORNERS


class ChildRegion:
    """One child region and its fine mesh.

    Attributes:
        elements: parent element indices of the region.
        parent_nodes: the parent nodes of those elements (sorted): what a hand-over or release carries.
        shared_nodes: parent node indices shared with the rest of the body (sorted).
        outside_nodes: parent node indices used by elements outside the region (sorted).

    and, made from the subdivision at their first use (``fine_made`` says whether they are):
        mesh: the fine mesh.
        parent_element, parent_xi: for each fine node, a parent element it lies in and its reference
            coordinates there (n_fine,), (n_fine, 3).
        interface_nodes: fine node indices on Gamma (sorted).
        trace: T, (len(interface_nodes), len(shared_nodes)) sparse: u_fine[interface] = T u_shared.
        fixed_nodes: fine nodes on the parent's fixed faces and not on Gamma.
        interior_nodes: the other fine nodes (free surface and inside).

    A body with many regions (the organ sample's 66) spends seconds subdividing them all, and a run
    touches a few: the parent's side of a region (its nodes, its port) needs no fine mesh.
    """

    FINE = ("mesh", "parent_element", "parent_xi", "interface_nodes", "trace", "fixed_nodes", "interior_nodes")

    def __init__(self, index, elements, parent_nodes, shared_nodes, outside_nodes, make_fine):
        self.index, self.elements, self.parent_nodes = index, elements, parent_nodes
        self.shared_nodes, self.outside_nodes = shared_nodes, outside_nodes
        self._make_fine, self._fine = make_fine, None

    @property
    def fine_made(self) -> bool:
        return self._fine is not None

    def __getattr__(self, name):  # only for what is not set: the fine mesh's parts
        if name in ChildRegion.FINE:
            if self.__dict__.get("_fine") is None:
                self._fine = dict(zip(ChildRegion.FINE, self._make_fine(self)))
            return self._fine[name]
        raise AttributeError(f"{type(self).__name__!r} object has no attribute {name!r}")

    def interpolate_parent(self, parent_mesh: Mesh, u_parent: np.ndarray) -> np.ndarray:
        """Parent displacement field (n_parent_nodes, 3) evaluated at every fine node: (n_fine, 3)."""
        element = parent_mesh.element
        out = np.empty((self.mesh.n_nodes, 3))
        for p in np.unique(self.parent_element):
            nodes = np.flatnonzero(self.parent_element == p)
            out[nodes] = element.shape(self.parent_xi[nodes]) @ u_parent[parent_mesh.cells[p]]
        return out


def _face_keys(element, cells):
    loops = np.array(element.face_corners)
    keys = np.sort(cells[:, loops], axis=2)  # (ne, faces, corners per face)
    return [tuple(k) for k in keys.reshape(-1, loops.shape[1])]


# A tetrahedron into eight (Bey's red refinement): four at the corners, four from the octahedron left,
# cut along the diagonal between the midpoints of edges 0-2 and 1-3. Vertices as corner pairs (a, b):
# the midpoint of a and b, (a, a) the corner itself.
_TET_EIGHT = (((0, 0), (0, 1), (0, 2), (0, 3)), ((0, 1), (1, 1), (1, 2), (1, 3)), ((0, 2), (1, 2), (2, 2), (2, 3)),
              ((0, 3), (1, 3), (2, 3), (3, 3)), ((0, 1), (0, 2), (0, 3), (1, 3)), ((0, 1), (0, 2), (1, 2), (1, 3)),
              ((0, 2), (0, 3), (1, 3), (2, 3)), ((0, 2), (1, 2), (1, 3), (2, 3)))


def _sub_element_coordinates(parent_element, child, n: int) -> np.ndarray:
    """Parent reference coordinates of every child node of every sub-element: (sub-elements, nc, 3)."""
    if parent_element.n_corners == 4:
        if child.n_corners != 4:
            raise MeshError(f"a tetrahedral parent needs tetrahedral children, not {child.name}")
        if n == 1:
            return child.nodes[None]
        if n != 2:
            raise MeshError(f"a tetrahedron is subdivided into eight (subdivision 2), not {n}^3")
        out = []
        for tet in _TET_EIGHT:
            v = np.array([0.5 * (TET_CORNERS[a] + TET_CORNERS[b]) for a, b in tet])
            if np.linalg.det(v[1:] - v[0]) < 0:  # keep the parent's orientation
                v[[1, 2]] = v[[2, 1]]
            out.append(v[0] + child.nodes @ (v[1:] - v[0]))  # the child's reference nodes mapped affinely
        return np.array(out)
    if child.n_corners != 8:
        raise MeshError(f"a hexahedral parent needs hexahedral children, not {child.name}")
    offsets = np.array([(i, j, k) for k in range(n) for j in range(n) for i in range(n)], dtype=float)
    return -1.0 + (2.0 * offsets[:, None, :] + child.nodes[None, :, :] + 1.0) / n


def subdivide(parent: Mesh, elements, n: int, child_element):
    """Fine mesh of ``elements`` of ``parent``, each split n x n x n in its own isoparametric map.

    Returns (mesh, generated) where ``generated`` lists, for every node of every sub-element before
    merging, (fine node, parent element, parent reference coordinates).
    """
    child = any_element(child_element)
    if int(n) != n or n < 1:
        raise MeshError(f"subdivision must be a positive integer, got {n!r}")
    xi_flat = _sub_element_coordinates(parent.element, child, int(n)).reshape(-1, 3)
    N = parent.element.shape(xi_flat)
    points, owners = [], []
    for p in elements:
        points.append(N @ parent.nodes[parent.cells[p]])
        owners.append(np.full(len(xi_flat), p))
    points = np.vstack(points)
    owners = np.concatenate(owners)
    xi_all = np.tile(xi_flat, (len(elements), 1))
    size = np.ptp(parent.nodes[parent.cells[elements]], axis=1).min()
    representative = np.array([b[0] for b in cKDTree(points).query_ball_point(points, 1e-9 * size,
                                                                              return_sorted=True)])
    unique, fine_of = np.unique(representative, return_inverse=True)
    mesh = Mesh(points[unique], fine_of.reshape(-1, child.n_nodes), child)
    return mesh, (fine_of, owners, xi_all)


class MultiLayerMesh:
    """A parent mesh with child regions (each one's fine mesh made at its first use).

    Args:
        parent: the coarse mesh.
        regions: one sequence of parent element indices per child region.
        child_element: element type of the fine meshes ("Hex32", "Hex20", ...).
        subdivision: n, each parent element of a region becomes n^3 fine elements.
        fixed_faces: the parent's faces held fixed (their fine nodes are fixed too).
        tool_boxes: per region, the x-y rectangle (lo, hi) over which the tool belongs to it; default
            the rectangle of its parent nodes (models.units.coarse.xy_boxes).
    """

    def __init__(self, parent: Mesh, regions, child_element="Hex32", subdivision=2,
                 fixed_faces: FaceSet | None = None, tool_boxes=None):
        self.parent = parent
        self.tool_boxes = tool_boxes
        self.child_element = any_element(child_element)
        self.subdivision = subdivision
        self.fixed_faces = fixed_faces if fixed_faces is not None else FaceSet(np.zeros(0, int), np.zeros(0, int))
        if int(subdivision) != subdivision or subdivision < 1:
            raise MeshError(f"subdivision must be a positive integer, got {subdivision!r}")
        _sub_element_coordinates(parent.element, self.child_element, int(subdivision))  # a wrong pair fails now
        self.regions = [self._build(i, r) for i, r in enumerate(regions)]

    def parent_fixed_nodes(self) -> np.ndarray:
        """Parent nodes on the fixed faces."""
        return self.parent.face_nodes(self.fixed_faces)

    def _build(self, index, elements) -> ChildRegion:
        parent = self.parent
        elements = np.unique(np.asarray(elements, dtype=np.int64))
        if not elements.size:
            raise MeshError(f"region {index} has no elements")
        if elements[0] < 0 or elements[-1] >= parent.n_elements:
            raise MeshError(f"region {index} names element outside 0..{parent.n_elements - 1}")
        outside = np.setdiff1d(np.arange(parent.n_elements), elements)
        if not outside.size:
            raise MeshError(f"region {index} covers the whole parent: nothing is left to couple to")
        outside_nodes = np.unique(parent.cells[outside])
        parent_nodes = np.unique(parent.cells[elements])
        shared = np.intersect1d(parent_nodes, outside_nodes)
        return ChildRegion(index, elements, parent_nodes, shared, outside_nodes, self._fine_parts)

    def _fine_parts(self, region: ChildRegion) -> tuple:
        """The region's fine mesh and what ties it to the parent (ChildRegion.FINE, in that order)."""
        parent, elements, shared = self.parent, region.elements, region.shared_nodes
        outside = np.setdiff1d(np.arange(parent.n_elements), elements)
        mesh, (fine_of, owners, xi) = subdivide(parent, elements, self.subdivision, self.child_element)

        element = parent.element
        outside_faces = set(_face_keys(element, parent.cells[outside]))
        region_keys = _face_keys(element, parent.cells[elements])
        nf = element.n_faces
        interface = [(elements[i // nf], i % nf) for i, k in enumerate(region_keys) if k in outside_faces]
        fixed = {(e, f) for e, f in zip(self.fixed_faces.elements, self.fixed_faces.faces)}
        on_fixed = [(e, f) for e in elements for f in range(nf) if (e, f) in fixed]

        shared_pos = {int(s): i for i, s in enumerate(shared)}
        rows: dict[int, np.ndarray] = {}
        for p, f in interface:
            local = element.face_nodes(f)
            sel = np.flatnonzero((owners == p) & element.on_face(xi, f))
            weights = parent.element.shape(xi[sel])[:, local]
            cols = np.array([shared_pos[int(g)] for g in parent.cells[p, local]])
            for node, w in zip(fine_of[sel], weights):
                row = np.zeros(len(shared))
                row[cols] = w
                rows.setdefault(int(node), row)
        interface_nodes = np.array(sorted(rows), dtype=np.int64)
        trace = sp.csr_matrix(np.array([rows[i] for i in interface_nodes]).reshape(-1, len(shared)))
        trace.data[np.abs(trace.data) < 1e-14] = 0.0
        trace.eliminate_zeros()

        fixed_nodes = set()
        for p, f in on_fixed:
            fixed_nodes.update(fine_of[(owners == p) & element.on_face(xi, f)].tolist())
        fixed_nodes = np.setdiff1d(np.array(sorted(fixed_nodes), dtype=np.int64), interface_nodes)
        interior = np.setdiff1d(np.arange(mesh.n_nodes), np.concatenate([interface_nodes, fixed_nodes]))

        first = np.unique(fine_of, return_index=True)[1]
        return mesh, owners[first], xi[first], interface_nodes, trace, fixed_nodes, interior
