"""Choosing child regions: patches of a structured block's top, or patches covering any body's touchable surface."""

import numpy as np

from models.errors import MeshError
from models.fe import FaceSet, Mesh


def top_patches(mesh: Mesh, patch=(2, 2), layers=1, origin_elements=None) -> list[np.ndarray]:
    """Regions tiling the top of a structured block: patch[0] x patch[1] elements, ``layers`` deep.

    ``origin_elements`` lists the (i, j) element offsets at which patches start; default: every
    non-overlapping patch from the corner.
    """
    lo, hi = mesh.nodes.min(0), mesh.nodes.max(0)
    centroid = mesh.nodes[mesh.cells[:, :8]].mean(axis=1)
    size = np.ptp(mesh.nodes[mesh.cells[:, :8]], axis=1).max(axis=0)  # element size along x, y, z
    counts = np.rint((hi - lo) / size).astype(int)
    if origin_elements is None:
        origin_elements = [(i, j) for j in range(0, counts[1] - patch[1] + 1, patch[1])
                           for i in range(0, counts[0] - patch[0] + 1, patch[0])]
    regions = []
    for i, j in origin_elements:
        low = lo + np.array([i, j, counts[2] - layers]) * size
        high = low + np.array([patch[0], patch[1], layers]) * size
        regions.append(np.flatnonzero(np.all((centroid > low) & (centroid < high), axis=1)))
    return regions


def outward_normals(mesh: Mesh, faces: FaceSet) -> tuple[np.ndarray, np.ndarray]:
    """(centroids, unit outward normals) of boundary ``faces`` from their corners: the normal of the
    corner loop's first three corners, turned away from its cell's centroid."""
    loops = np.array(mesh.element.face_corners)[faces.faces]  # (faces, corners per face)
    corners = mesh.nodes[mesh.cells[faces.elements[:, None], loops]]  # (faces, k, 3)
    centroid = corners.mean(axis=1)
    normal = np.cross(corners[:, 1] - corners[:, 0], corners[:, 2] - corners[:, 0])
    cell_centroid = mesh.nodes[mesh.cells[faces.elements, :mesh.element.n_corners]].mean(axis=1)
    normal *= np.sign(np.einsum("ij,ij->i", normal, centroid - cell_centroid))[:, None]
    return centroid, normal / np.linalg.norm(normal, axis=1)[:, None]


def surface_patches(mesh: Mesh, fixed: FaceSet, size: float, depth: float, overlap: float = 0.5,
                    facing: float = 0.2) -> tuple[list[np.ndarray], list[tuple]]:
    """Child regions picked automatically: overlapping patches covering the touchable surface.

    The tool comes from above (+z), and the coarse unit picks a region by the tool's x-y position, so
    the touchable surface is the boundary seen from above: the faces not fixed whose outward normal has
    a z-component above ``facing``. Squares of side ``size`` (m) on a grid of pitch
    ``size * (1 - overlap)`` cover its x-y shadow with a margin, so that every point of it lies at
    least ``size * overlap / 2`` inside some square: more than the coarse unit's switching hysteresis
    (a tenth of the side) for overlap >= 0.2. Each square that a touchable face reaches is a region:
    the cells within ``depth`` (m) of the surface there whose centroids lie over the square widened
    by one face size, and every cell owning a touchable face over the square, so that the region's
    fine surface lies under the whole square and its interface at least a face size outside it.

    Returns (regions: parent cell indices each, boxes: each square's (lo, hi) x-y corners, the tool
    boxes of models.multilayer.MultiLayerMesh). Written here: no mesh library picks child regions
    for a multi-layer mesh."""
    from scipy.spatial import cKDTree

    if not 0.0 <= overlap < 1.0 or size <= 0 or depth <= 0:
        raise MeshError(f"surface patches need size > 0, depth > 0 and 0 <= overlap < 1 (got {size}, {depth}, "
                        f"{overlap})")
    boundary = mesh.boundary_faces()
    held = set(zip(fixed.elements.tolist(), fixed.faces.tolist()))
    free = np.array([(e, f) not in held for e, f in zip(boundary.elements.tolist(), boundary.faces.tolist())],
                    dtype=bool)
    centroid, normal = outward_normals(mesh, boundary)
    top = free & (normal[:, 2] > facing)
    if not top.any():
        raise MeshError("no boundary face faces the tool (+z) outside the fixed set: nothing to touch")
    loops = np.array(mesh.element.face_corners)
    owners = boundary.elements[top]
    corners = mesh.cells[owners[:, None], loops[boundary.faces[top]]]  # (faces, k) node indices
    corner_xy = mesh.nodes[corners, :2]  # (faces, k, 2)
    reach = float(np.median(np.ptp(corner_xy, axis=1).max(axis=1)))  # a typical face's x-y extent, m
    xy = centroid[top, :2]
    cell_centroid = mesh.nodes[mesh.cells[:, :mesh.element.n_corners]].mean(axis=1)
    lo, hi = corner_xy.reshape(-1, 2).min(0), corner_xy.reshape(-1, 2).max(0)
    pitch = size * (1.0 - overlap)
    span = hi - lo + size * overlap  # the shadow and a margin of half the guaranteed depth on each side
    counts = np.maximum(1, np.ceil((span - size) / pitch).astype(int) + 1) if pitch > 0 else np.ones(2, int)
    start = (lo + hi) / 2 - ((counts - 1) * pitch + size) / 2  # the grid centred on the shadow
    regions, boxes = [], []
    for j in range(counts[1]):
        for i in range(counts[0]):
            low = start + np.array([i, j]) * pitch
            wide_lo, wide_hi = low - reach, low + size + reach
            over = np.all((corner_xy >= low) & (corner_xy <= low + size), axis=2).any(axis=1)
            over |= np.all((xy >= low) & (xy <= low + size), axis=1)
            if not over.any():
                continue
            reached = np.all((xy >= wide_lo) & (xy <= wide_hi), axis=1)
            near = cKDTree(mesh.nodes[np.unique(corners[reached])])
            candidates = np.flatnonzero(np.all((cell_centroid[:, :2] >= wide_lo) & (cell_centroid[:, :2] <= wide_hi),
                                               axis=1))
            close = candidates[near.query(cell_centroid[candidates])[0] <= depth]
            cells = np.union1d(close, owners[reached])
            if not any(np.array_equal(cells, r) for r in regions):
                regions.append(cells)
                boxes.append((low, low + size))
    return regions, boxes
