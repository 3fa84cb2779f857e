"""Choosing child regions of a structured parent block."""

import numpy as np

from models.fe import Mesh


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
