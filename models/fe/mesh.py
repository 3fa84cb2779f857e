"""Hexahedral meshes: nodes, connectivity, element type, node and face sets, Jacobian checks."""

from dataclasses import dataclass
from typing import Callable

import numpy as np

from models.errors import MeshError
from models.fe.elements import HexElement, any_element

Predicate = Callable[[np.ndarray], np.ndarray]


@dataclass(frozen=True)
class FaceSet:
    """Element faces: ``elements[i]`` owns local face ``faces[i]`` (0..5: -x, +x, -y, +y, -z, +z)."""

    elements: np.ndarray
    faces: np.ndarray

    def __len__(self) -> int:
        return len(self.elements)


class Mesh:
    """A mesh of one hexahedral element type.

    Args:
        nodes: (n_nodes, 3) coordinates in metres.
        cells: (n_elements, element.n_nodes) node indices in the element's local order.
        element: a :class:`HexElement` or its name.

    Raises MeshError on a wrong shape, an out-of-range node index, or an element whose Jacobian
    determinant is not positive at a quadrature point or a corner (named by element index).
    """

    def __init__(self, nodes, cells, element):
        self.element: HexElement = any_element(element)
        self.nodes = np.ascontiguousarray(nodes, dtype=float)
        self.cells = np.ascontiguousarray(cells, dtype=np.int64)
        self._validate_shapes()
        self.check_jacobians()

    @property
    def n_nodes(self) -> int:
        return len(self.nodes)

    @property
    def n_elements(self) -> int:
        return len(self.cells)

    @property
    def n_dofs(self) -> int:
        return 3 * self.n_nodes

    def _validate_shapes(self):
        if self.nodes.ndim != 2 or self.nodes.shape[1] != 3:
            raise MeshError(f"nodes must have shape (n, 3), got {self.nodes.shape}")
        if not np.all(np.isfinite(self.nodes)):
            bad = np.flatnonzero(~np.all(np.isfinite(self.nodes), axis=1))
            raise MeshError(f"node {bad[0]} has a non-finite coordinate")
        nn = self.element.n_nodes
        if self.cells.ndim != 2 or self.cells.shape[1] != nn:
            raise MeshError(f"{self.element.name} cells must have shape (n, {nn}), got {self.cells.shape}")
        if self.cells.size and (self.cells.min() < 0 or self.cells.max() >= self.n_nodes):
            bad = np.flatnonzero((self.cells < 0).any(1) | (self.cells >= self.n_nodes).any(1))
            raise MeshError(f"element {bad[0]} refers to a node outside 0..{self.n_nodes - 1}")

    def jacobian_determinants(self, points: np.ndarray) -> np.ndarray:
        """det(dx/dxi) of every element at reference ``points`` (n_points, 3): (n_elements, n_points)."""
        dN = self.element.shape_derivatives(points)
        J = np.einsum("qaj,eai->eqij", dN, self.nodes[self.cells])  # J[e, q, i, j] = dx_i / dxi_j
        return np.linalg.det(J)

    def check_jacobians(self):
        """Raise MeshError naming the first element that is degenerate or inverted."""
        if not self.n_elements:
            return
        points, _ = self.element.quadrature()
        detj = self.jacobian_determinants(np.vstack([points, self.element.nodes[:self.element.n_corners]]))
        scale = np.ptp(self.nodes[self.cells], axis=1).max(axis=1) ** 3
        worst = detj.min(axis=1) / np.where(scale > 0, scale, 1.0)
        bad = np.flatnonzero(worst <= 1e-12)
        if bad.size:
            e = int(bad[0])
            kind = "inverted (negative Jacobian)" if detj[e].min() < 0 else "degenerate (zero Jacobian)"
            more = f" and {bad.size - 1} more" if bad.size > 1 else ""
            raise MeshError(f"element {e} is {kind}{more}: check its node order and coordinates")

    def node_set(self, predicate: Predicate) -> np.ndarray:
        """Indices of nodes whose coordinates satisfy ``predicate(x)``, x of shape (n_nodes, 3)."""
        mask = np.asarray(predicate(self.nodes), dtype=bool)
        if mask.shape != (self.n_nodes,):
            raise MeshError(f"node predicate must return one bool per node, got shape {mask.shape}")
        return np.flatnonzero(mask)

    def boundary_faces(self, elements=None) -> FaceSet:
        """Faces that belong to exactly one element (of all, or of the given element indices)."""
        elements = np.arange(self.n_elements) if elements is None else np.asarray(elements, dtype=np.int64)
        loops = np.array(self.element.face_corners)  # (faces, corners per face)
        corners = self.cells[elements][:, loops]
        keys = np.sort(corners.reshape(-1, loops.shape[1]), axis=1)
        _, inverse, counts = np.unique(keys, axis=0, return_inverse=True, return_counts=True)
        on_boundary = np.flatnonzero(counts[inverse.ravel()] == 1)
        return FaceSet(elements=elements[on_boundary // len(loops)], faces=on_boundary % len(loops))

    def face_set(self, predicate: Predicate) -> FaceSet:
        """Boundary faces all of whose nodes satisfy ``predicate(x)``."""
        inside = np.zeros(self.n_nodes, dtype=bool)
        inside[self.node_set(predicate)] = True
        boundary = self.boundary_faces()
        keep = [i for i, (e, f) in enumerate(zip(boundary.elements, boundary.faces))
                if inside[self.cells[e, self.element.face_nodes(f)]].all()]
        return FaceSet(elements=boundary.elements[keep], faces=boundary.faces[keep])

    def face_nodes(self, faces: FaceSet) -> np.ndarray:
        """Sorted unique global node indices on ``faces``."""
        if not len(faces):
            return np.zeros(0, dtype=np.int64)
        return np.unique(np.concatenate(
            [self.cells[e, self.element.face_nodes(f)] for e, f in zip(faces.elements, faces.faces)]))

    def volume(self) -> float:
        """Total volume in m^3, by the element's default quadrature."""
        points, weights = self.element.quadrature()
        return float((self.jacobian_determinants(points) * weights).sum())
