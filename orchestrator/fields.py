"""Field snapshots as VTU time series (ParaView opens the .pvd), and a picture of the deformed body.

An FMU whose output vector ``field.u`` holds node displacements ships the mesh they live on in its
resources: fields/field.u.vtu, or fields/field.u.<region_index>.vtu when the mesh depends on the
unit's region_index parameter (a child region's fine mesh). The orchestrator reads that file; it knows
no physics.
"""

import math
from pathlib import Path

import numpy as np


def field_mesh(resources: Path, field: str, parameters: dict):
    """The meshio mesh for ``field`` in an FMU's resources, or None."""
    import meshio

    folder = Path(resources) / "fields"
    if not folder.is_dir():
        return None
    region = parameters.get("region_index", 0)
    for name in (f"{field}.{region}.vtu", f"{field}.vtu"):
        if (folder / name).is_file():
            return meshio.read(folder / name)
    return None


class VtuSeries:
    """A field's frames as <key>/frame_NNNNNN.vtu, written as they come, and <key>.pvd listing them
    (rewritten every ``every`` frames and at close, so a run stopped any way keeps a readable series).
    Displacement is point data (n_nodes, 3); frames that are not finite (unit inactive) are skipped."""

    def __init__(self, folder: Path, key: str, mesh, every: int = 20):
        self.folder, self.key, self.mesh, self.every = Path(folder), key, mesh, every
        (self.folder / key).mkdir(parents=True, exist_ok=True)
        self.entries = []
        self.count = 0

    def add(self, t: float, values, cell_data=None):
        """A frame: ``values`` node displacements, ``cell_data`` name -> one value per cell (a cut's
        removed elements), beside the mesh's own cell data."""
        import meshio

        index, self.count = self.count, self.count + 1
        if not np.all(np.isfinite(values)):
            return
        n = len(self.mesh.points)
        u = np.asarray(values, dtype=float)[: 3 * n].reshape(n, 3)
        name = f"frame_{index:06d}.vtu"
        cells = dict(self.mesh.cell_data)
        for key, per_cell in (cell_data or {}).items():
            cells[key] = [np.asarray(per_cell, dtype=float)]
        meshio.write(self.folder / self.key / name, meshio.Mesh(self.mesh.points, self.mesh.cells,
                                                                 point_data={"displacement": u}, cell_data=cells),
                     compression=None)  # written during the run: zlib cost more than the few kB it saves
        self.entries.append(f'    <DataSet timestep="{t:.9g}" file="{self.key}/{name}"/>')
        if len(self.entries) % self.every == 1:
            self.write_collection()

    def write_collection(self) -> Path:
        pvd = self.folder / f"{self.key}.pvd"
        pvd.write_text('<?xml version="1.0"?>\n<VTKFile type="Collection" version="0.1">\n  <Collection>\n'
                       + "\n".join(self.entries) + "\n  </Collection>\n</VTKFile>\n")
        return pvd


HEX_FACES = ((0, 4, 7, 3), (1, 2, 6, 5), (0, 1, 5, 4), (3, 7, 6, 2), (0, 3, 2, 1), (4, 5, 6, 7))


TET_FACES = ((0, 2, 1), (0, 1, 3), (1, 2, 3), (0, 3, 2))


def boundary_faces(mesh, keep=None):
    """(faces of corner node indices on the boundary of the mesh's cells where ``keep`` (bool per cell;
    None: all) is set: quadrilaterals of bricks or triangles of tetrahedra, the cell each belongs to). With
    cells left out (cut away) the faces they shared with the others are boundary: a trench shows its walls."""
    hexes = [c.data[:, :8] for c in mesh.cells if c.type.startswith("hexahedron")]
    cells, loops = (np.concatenate(hexes), HEX_FACES) if hexes else (
        np.concatenate([c.data[:, :4] for c in mesh.cells if c.type.startswith("tetra")]), TET_FACES)
    cell_of_face = np.repeat(np.arange(len(cells)), len(loops))
    faces = cells[:, np.array(loops)].reshape(-1, len(loops[0]))
    if keep is not None:
        kept = np.asarray(keep, bool)[cell_of_face]
        faces, cell_of_face = faces[kept], cell_of_face[kept]
    _, inverse, counts = np.unique(np.sort(faces, axis=1), axis=0, return_inverse=True, return_counts=True)
    on_boundary = counts[inverse.ravel()] == 1
    return faces[on_boundary], cell_of_face[on_boundary]


def colour_scale_mm(magnitude_mm: float, size_m: float) -> float:
    """Top of the |u| colour scale, mm: the largest displacement, but never below a thousandth of the
    body's size, so that a body barely touched stays one colour instead of showing a dent."""
    return max(magnitude_mm, 1e-3 * size_m * 1e3)


REGION_BITS = 62  # regions per int64 word of a coarse field mesh's region_mask (fmus.build writes it)


def in_region(masks, k: int) -> np.ndarray:
    """Whether each cell of a coarse field mesh is in region ``k``, from its cell data region_mask
    (meshio's list per cell block): bit k of one int64 per cell, or bit k % REGION_BITS of word
    k // REGION_BITS of several when there are more regions (fmus.build.write_field_meshes)."""
    mask = np.concatenate(masks)
    word = mask if mask.ndim == 1 else mask[:, k // REGION_BITS]
    return ((word >> (k % REGION_BITS if mask.ndim > 1 else k)) & 1).astype(bool)


def exaggeration_for(largest_m: float, size_m: float, aim: float = 0.05) -> float:
    """A displacement scale that makes the largest displacement about ``aim`` of the body's size, rounded
    to 1, 2 or 5 times a power of ten, and never below 1 (true scale): a 0.5 mm press on a 10 cm body is
    invisible at true scale and shows only as colour."""
    if not largest_m > 0 or not size_m > 0:
        return 1.0
    want = aim * size_m / largest_m
    if want <= 1.0:
        return 1.0
    power = 10.0 ** math.floor(math.log10(want))
    return max(1.0, max(k * power for k in (1, 2, 5) if k * power <= want))


def largest_of_cells(mesh, values, keep=None) -> float:
    """The largest of ``values`` (one per node) over every node of the cells where ``keep`` is set (None:
    all): a quadratic cell's mid-side nodes too, where a Tet10 dent's peak can sit, which the faces'
    corners would miss."""
    cells = np.concatenate([c.data for c in mesh.cells])
    drawn = cells if keep is None else cells[np.asarray(keep, bool)]
    return float(np.asarray(values)[np.unique(drawn)].max()) if drawn.size else 0.0


def deformed_picture(mesh, displacement, path: Path, tool=None, title="", exaggeration="auto", highlight=None,
                     highlight_label="active region", hidden=None, overlay=None, overlay_label="fine mesh",
                     inspect=None):
    """A 3-D picture of the mesh's boundary displaced by ``displacement`` (n, 3) m, coloured by |u|;
    the boundary faces of the cells where ``highlight`` (bool per cell) is set are outlined in red,
    cells where ``hidden`` is set are left out, ``overlay`` = (mesh, displacement) is drawn over them
    (the active child's fine mesh in the coarse mesh's hole), and the tool tip is drawn on top.
    ``exaggeration`` scales the displacement ("auto": exaggeration_for the largest one; 1: true scale),
    written in the title; the colour scale's range is said there too when it is wider than the data (a
    body barely touched: colour_scale_mm). ``inspect(figure, facts)``, when given, sees the drawn figure
    before it is saved, with what it shows (the largest |u| and the colour scale's top, mm)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.lines import Line2D
    from matplotlib.ticker import MaxNLocator
    from mpl_toolkits.mplot3d.art3d import Line3DCollection, Poly3DCollection

    def surface(mesh, displacement, keep=None):
        faces, cell_of_face = boundary_faces(mesh, keep)
        u = np.asarray(displacement, dtype=float).reshape(-1, 3)[: len(mesh.points)]
        magnitude = np.linalg.norm(u, axis=1) * 1e3  # mm
        return (mesh.points + exaggeration * u)[faces] * 100, magnitude[faces].mean(axis=1), cell_of_face, \
            largest_of_cells(mesh, magnitude, keep)

    keep = None if hidden is None else ~np.asarray(hidden, bool)
    if exaggeration == "auto":
        shown = [displacement] + ([overlay[1]] if overlay is not None else [])
        largest_m = max(float(np.linalg.norm(np.asarray(d, dtype=float).reshape(-1, 3), axis=1).max(initial=0.0))
                        for d in shown)
        exaggeration = exaggeration_for(largest_m, float(np.ptp(mesh.points, axis=0).max()))
    parts = [surface(mesh, displacement, keep)]
    if overlay is not None:  # (mesh, displacement[, cells left out: removed by a cut])
        over_hidden = overlay[2] if len(overlay) > 2 else None
        parts.append(surface(overlay[0], overlay[1], None if over_hidden is None else ~np.asarray(over_hidden, bool)))
    lo, hi = mesh.points.min(0) * 100, mesh.points.max(0) * 100
    # the scale and the title from the nodes of the cells drawn (a face is coloured by its corners' mean, so
    # none is coloured above the scale, and a sharp dent's peak is not hidden by its faces' means)
    largest = max(peak for *_, peak in parts)
    top = colour_scale_mm(largest, float((hi - lo).max()) / 100)
    fig = plt.figure(figsize=(7, 5))
    ax = fig.add_subplot(projection="3d")
    ax.computed_zorder = False  # overlays (region outline, tool) stay on top of the body
    cmap = plt.get_cmap("viridis")
    for k, (xyz, colour, _, _) in enumerate(parts):
        ax.add_collection3d(Poly3DCollection(xyz, facecolors=cmap(colour / top), edgecolor="k",
                                             linewidths=0.2 if k == 0 else 0.1, zorder=1 + k))
    legend = []
    xyz, _, cell_of_face, _ = parts[0]
    marked = np.zeros(len(xyz), bool) if highlight is None else np.asarray(highlight, bool)[cell_of_face]
    if marked.any():
        n = xyz.shape[1]  # corners per face: 4 (bricks) or 3 (tetrahedra)
        edges = np.concatenate([xyz[marked][:, [k, (k + 1) % n]] for k in range(n)])
        ax.add_collection3d(Line3DCollection(edges, colors="red", linewidths=2.0, zorder=3))
        legend.append(Line2D([], [], color="red", lw=2.0, label=highlight_label))
    if overlay is not None:
        legend.append(Line2D([], [], color="k", lw=0.5, label=overlay_label))
    if tool is not None and np.all(np.isfinite(tool)):
        legend.append(_draw_tool(ax, np.asarray(tool, dtype=float), mesh, displacement, exaggeration))
    if legend:
        ax.legend(handles=legend, loc="upper left", fontsize=8)
    scale = "true scale" if exaggeration == 1 else f"displacement x{exaggeration:g}"
    colours = "" if top <= largest * (1 + 1e-9) else f"\n(colours 0-{top:.3g} mm, the scale's least)"
    ax.set(xlim=(lo[0], hi[0]), ylim=(lo[1], hi[1]), zlim=(lo[2], hi[2] + 0.5), xlabel="x (cm)", ylabel="y (cm)",
           zlabel="z (cm)", title=f"{title}\n({scale}, |u| up to {largest:.3g} mm){colours}")
    ax.set_box_aspect(np.maximum(hi - lo, 1e-9))
    ax.zaxis.set_major_locator(MaxNLocator(4))  # a flat body's short z axis took a label every 5 mm, overlapping
    fig.colorbar(plt.cm.ScalarMappable(cmap=cmap, norm=plt.Normalize(0, top)), ax=ax, shrink=0.6,
                 pad=0.14, label="|u| (mm)")
    fig.tight_layout()
    if inspect is not None:
        fig.canvas.draw()
        inspect(fig, {"largest_mm": largest, "colour_top_mm": top, "exaggeration": exaggeration})
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def _draw_tool(ax, tool, mesh, displacement, exaggeration):
    """The tool tip on the drawn surface (moved as the body point under it is, exaggerated); its legend."""
    if exaggeration != 1:
        u_all = np.asarray(displacement, dtype=float).reshape(-1, 3)[: len(mesh.points)]
        near = int(np.argmin(np.linalg.norm((mesh.points - tool)[:, :2], axis=1)))
        tool = tool + (exaggeration - 1) * u_all[near]
    return ax.scatter(*(tool * 100), color="red", edgecolor="k", s=60, depthshade=False, zorder=4, label="tool tip")


def tick_overlaps(fig) -> list[str]:
    """The tick labels of a drawn figure that overlap another of their axis ("z: 0.0 and 0.5")."""
    renderer = fig.canvas.get_renderer()
    out = []
    for ax in fig.axes:
        axes = [getattr(ax, f"{n}axis") for n in ("x", "y", "z") if hasattr(ax, f"{n}axis")]
        for axis in axes:
            labels = [t for t in axis.get_ticklabels() if t.get_visible() and t.get_text()]
            boxes = [t.get_window_extent(renderer) for t in labels]
            for i in range(len(boxes)):
                for j in range(i + 1, len(boxes)):
                    if boxes[i].overlaps(boxes[j]):
                        out.append(f"{axis.axis_name}: {labels[i].get_text()} and {labels[j].get_text()}")
    return out


def last_frames(fields_folder: Path) -> dict:
    """A run's fields/<key>.pvd series read back: key -> (mesh of the last frame, its displacement (n, 3),
    its time). What ``norton-cosim plot`` redraws deformed.png from."""
    import re

    import meshio

    out = {}
    for pvd in sorted(Path(fields_folder).glob("*.pvd")):
        entries = re.findall(r'timestep="([^"]+)" file="([^"]+)"', pvd.read_text())
        if not entries:
            continue
        t, file = entries[-1]
        mesh = meshio.read(Path(fields_folder) / file)
        out[pvd.stem] = (mesh, np.asarray(mesh.point_data["displacement"]), float(t))
    return out
