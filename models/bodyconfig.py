"""Build configuration of the body: what fixes the mesh topology and so the FMUs' port sizes: a
structured block, or a mesh read from a file with its fixed faces and child regions given by boxes,
by the file's named sets, or picked automatically over the touchable surface."""

from dataclasses import asdict, dataclass, field

import numpy as np

from models.errors import ModelError
from models.fe import FaceSet, Mesh, box_mesh
from models.multilayer import MultiLayerMesh
from models.regions import surface_patches, top_patches

_LAYERS: dict = {}  # configuration (its repr) -> its MultiLayerMesh, for BodyConfig.layers
_LAYERS_KEPT = 4

MIN_DEPTH_EDGES = 1.2  # automatic regions reach at least this many typical cell edges below the surface

# keys that only a body from a mesh file takes
FILE_KEYS = ("mesh_options", "fixed_box", "fixed_set", "region_boxes", "region_sets", "regions", "region_size", "region_depth",
             "region_overlap", "fixed_nodes", "region_cells")


@dataclass(frozen=True)
class BodyConfig:
    """A structured block, its bottom face fixed, with child regions on its top.

    Defaults: the paper's body, 5 x 4 x 2 Hex20 bricks (10 x 8 x 4 cm); two regions of 2 x 2 x 1
    parent bricks (x 2-6 cm and 4-8 cm, y 2-6 cm), each refined 2 x 2 x 2 into Hex32 (32 cubic bricks
    per region). The regions overlap by one column of parent bricks so that a sliding tool changes
    region where both children resolve it, away from their interfaces: with adjacent regions the tool
    sits on the old child's interface just before the switch, where the rendered force rang by up to
    29 mN on 36 mN against a monolithic reference (tests/test_region_switch.py measures both layouts).
    """

    element: str = "Hex20"
    divisions: tuple = (5, 4, 2)
    size: tuple = (0.10, 0.08, 0.04)
    child_element: str = "Hex32"
    subdivision: int = 2
    patch: tuple = (2, 2)
    region_origins: tuple = ((1, 1), (2, 1))
    # a body from a mesh file (load_config reads it and keeps its nodes and cells here, so that the
    # configuration an FMU carries is the body). Fixed: the boundary faces wholly inside ``fixed_box``,
    # or whose corners are all in the file's set ``fixed_set``. Child regions, one way of three: each
    # of ``region_boxes`` the cells whose centroids lie in it; each of ``region_sets`` a named cell
    # set of the file; or ``regions = "auto"``: overlapping patches of side ``region_size`` and depth
    # ``region_depth`` covering the surface the tool can touch (models.regions.surface_patches).
    # Boxes are ((x0, y0, z0), (x1, y1, z1)), m. load_config resolves the named sets into
    # ``fixed_nodes`` and ``region_cells`` (indices into nodes and cells), which the FMUs carry.
    mesh: str = ""
    mesh_options: dict = field(default_factory=dict)  # a mesh script's make() arguments (mesh = "script.py")
    nodes: tuple = ()
    cells: tuple = ()
    fixed_box: tuple = ()
    fixed_set: str = ""
    region_boxes: tuple = ()
    region_sets: tuple = ()
    regions: str = ""
    region_size: float = 0.0
    region_depth: float = 0.0
    region_overlap: float = 0.5
    fixed_nodes: tuple = ()
    region_cells: tuple = ()

    def box(self) -> tuple[np.ndarray, np.ndarray]:
        """(lowest, highest) x, y, z of the body, m: its nodes', or the block's from the origin."""
        if self.nodes:
            nodes = np.asarray(self.nodes, dtype=float)
            return nodes.min(axis=0), nodes.max(axis=0)
        return np.zeros(3), np.asarray(self.size, dtype=float)

    @classmethod
    def from_dict(cls, data: dict) -> "BodyConfig":
        known = {k for k in cls.__dataclass_fields__}
        derived = {"width", "region_nodes", "parent_nodes", "fine_nodes"}
        unknown = set(data) - known - derived
        if unknown:
            raise ModelError(f"unknown build configuration keys: {', '.join(sorted(unknown))}")
        tuples = {k: tuple(tuple(x) if isinstance(x, list) else x for x in v) if isinstance(v, list) else v
                  for k, v in data.items() if k not in derived}
        return cls(**tuples)

    def to_dict(self) -> dict:
        """The configuration with what it implies: port width and the largest region's node count."""
        d = asdict(self)
        layers = self.layers()
        d["width"] = self.port_width(layers)
        d["region_nodes"] = max(r.parent_nodes.size for r in layers.regions)
        d["parent_nodes"] = layers.parent.n_nodes
        d["fine_nodes"] = max(r.mesh.n_nodes for r in layers.regions)
        return d

    @property
    def n_regions(self) -> int:
        if not self.cells:
            return len(self.region_origins)
        return len(self.region_cells or self.region_boxes) if self.regions != "auto" else len(self.layers().regions)

    def layers(self) -> MultiLayerMesh:
        """The multi-layer mesh of this configuration, made on first use and kept (the configuration is
        frozen), and shared with every equal configuration in this process: a build makes each facade
        and writes its field meshes from its own copy of the configuration, and the organ sample's 66
        regions take seconds to subdivide. Nothing changes a MultiLayerMesh once it is made."""
        made = self.__dict__.get("_layers")
        if made is None:
            key = repr(sorted(asdict(self).items()))
            made = _LAYERS.pop(key, None)
            if made is None:
                made = self._make_layers()
            _LAYERS[key] = made  # the newest last
            while len(_LAYERS) > _LAYERS_KEPT:
                _LAYERS.pop(next(iter(_LAYERS)))
            object.__setattr__(self, "_layers", made)  # not a field: asdict and comparison ignore it
        return made

    def _make_layers(self) -> MultiLayerMesh:
        if self.cells:
            return self._file_layers()
        plain = BodyConfig()
        stray = [k for k in FILE_KEYS if getattr(self, k) != getattr(plain, k)]
        if stray:
            raise ModelError(f"{', '.join(stray)}: only for a body from a mesh file (give mesh = \"file\")")
        self._check_block()
        mesh = box_mesh(self.element, *self.divisions, size=self.size)
        fixed = mesh.face_set(lambda x: np.isclose(x[:, 2], 0.0))
        regions = top_patches(mesh, patch=self.patch, origin_elements=[tuple(o) for o in self.region_origins])
        self._check_borders(mesh, regions)
        return MultiLayerMesh(mesh, regions, self.child_element, self.subdivision, fixed)

    def _check_borders(self, mesh, regions, names=None, fix=None):
        """Two regions that touch along a side must overlap: the coarse unit hands the tool from one to the
        other by its x-y box with a hysteresis, so at a shared edge the old child stays active past its own
        edge, where its fine mesh ends (the README's long block with regions at bricks 1-3 and 4-5: force
        swings of 9-128 mN against 25-40 mN). A corner in common, or a brick between them, is fine. ``names``:
        how each region was given (default its region_origins); ``fix``: what to change."""
        nodes = [np.unique(mesh.cells[r]) for r in regions]
        boxes = [(mesh.nodes[n][:, :2].min(0), mesh.nodes[n][:, :2].max(0)) for n in nodes]

        def covered(point, others):  # another region's box holds the side well inside (the coarse unit's 0.1)
            return any(np.min(np.minimum(point - lo, hi - point)) > 0.1 * np.min(hi - lo)
                       for k, (lo, hi) in enumerate(boxes) if k in others)

        problems = []
        for i in range(len(regions)):
            for j in range(i + 1, len(regions)):
                if np.intersect1d(regions[i], regions[j]).size:
                    continue  # they overlap: the hand-over happens inside both
                shared = np.intersect1d(nodes[i], nodes[j])
                side = mesh.nodes[shared][:, :2] if shared.size else np.zeros((0, 2))
                if (shared.size and np.ptp(side, axis=0).max() > 1e-9 * np.ptp(mesh.nodes, axis=0).max()
                        and not covered(side.mean(0), set(range(len(regions))) - {i, j})):
                    if names is None:
                        a, b = f"region_origins {list(self.region_origins[i])}", f"{list(self.region_origins[j])}"
                    else:
                        a, b = names[i], names[j]
                    problems.append(f"regions {i} ({a}) and {j} ({b}) touch along a side without overlapping, so a "
                                    "slide across it leaves the first child's mesh before the hand-over: "
                                    f"{fix or 'give them a brick in common, or leave a brick between them'}")
        if problems:
            raise ModelError("; ".join(problems))

    def _check_block(self):
        """The block's numbers, each problem in one line: three positive whole divisions, three positive sizes,
        a patch of two whole counts within the top, and every region's origin with its patch on the block
        (one partly outside was clipped to what lay inside, silently)."""
        def whole(values, n):
            return (isinstance(values, (tuple, list)) and len(values) == n
                    and all(isinstance(v, int) and not isinstance(v, bool) and v > 0 for v in values))

        problems = []
        if not whole(self.divisions, 3):
            problems.append(f"divisions must be three whole numbers of bricks > 0 (x, y, z), got {list(self.divisions)}")
        if not (len(self.size) == 3 and all(isinstance(v, (int, float)) and v > 0 for v in self.size)):
            problems.append(f"size must be three lengths > 0 (x, y, z), m, got {list(self.size)}")
        if not whole(self.patch, 2):
            problems.append(f"patch must be two whole numbers of bricks > 0 (x, y), got {list(self.patch)}")
        if not problems:
            for k, origin in enumerate(self.region_origins):
                ok = len(origin) == 2 and all(isinstance(v, int) and not isinstance(v, bool) for v in origin)
                if not ok or not all(0 <= o <= d - p for o, d, p in zip(origin, self.divisions, self.patch)):
                    problems.append(f"region_origins[{k}] = {list(origin)}: a {self.patch[0]} x {self.patch[1]} patch starts "
                                    f"at whole brick offsets from 0 to {self.divisions[0] - self.patch[0]} in x and 0 to "
                                    f"{self.divisions[1] - self.patch[1]} in y on this {self.divisions[0]} x "
                                    f"{self.divisions[1]} block")
        if problems:
            raise ModelError("; ".join(problems))

    def _file_layers(self) -> MultiLayerMesh:
        mesh = Mesh(np.array(self.nodes, dtype=float), np.array(self.cells, dtype=np.int64), self.element)
        where = f"{self.mesh or 'the mesh'}"
        fixed = self._fixed_faces(mesh, where)
        ways = [name for name, given in (("region_boxes", self.region_boxes), ("region_sets", self.region_sets),
                                         ('regions = "auto"', self.regions)) if given]
        if self.regions not in ("", "auto"):
            raise ModelError(f'{where}: regions = "{self.regions}": the one choice is "auto" (or give region_boxes '
                             "or region_sets)")
        if len(ways) > 1:
            raise ModelError(f"{where}: child regions given {len(ways)} ways ({', '.join(ways)}); give one")
        boxes = None
        if self.region_cells:
            regions = [np.array(r, dtype=np.int64) for r in self.region_cells]
        elif self.regions == "auto":
            edge = _typical_edge(mesh)
            size = self.region_size or 6.0 * edge
            depth = self.region_depth or size / 2
            if depth < MIN_DEPTH_EDGES * edge:
                raise ModelError(
                    f"{where}: region_depth {depth} m is under {MIN_DEPTH_EDGES} cell edges ({MIN_DEPTH_EDGES * edge:.4f} m "
                    "here): a child one cell deep under a pressing tool starts wrong at a hand-over (measured on the "
                    "organ sample at 0.6 edges: the force fell from 79 to 42 mN at the switch and rang for 0.1 s)")
            regions, boxes = surface_patches(mesh, fixed, size, depth, self.region_overlap)
        elif self.region_sets:
            raise ModelError(f"{where}: region_sets are resolved when the mesh file is read (fmus.build.load_config)")
        else:
            regions = self._box_regions(mesh, where)
        if not regions:
            raise ModelError(f"{where}: give at least one child region (region_boxes, region_sets or "
                             'regions = "auto")')
        if boxes is None:  # (automatic patches overlap by construction)
            given = [f"region_sets[{k}] {n!r}" for k, n in enumerate(self.region_sets)] if self.region_sets else (
                [f"region_boxes[{k}]" for k in range(len(regions))] if self.region_boxes else None)
            try:
                self._check_borders(mesh, regions, given or [f"region_cells[{k}]" for k in range(len(regions))],
                                    "give them cells in common (widen a box), or leave a cell between them")
            except ModelError as exc:
                raise ModelError(f"{where}: {exc}") from None
        return MultiLayerMesh(mesh, regions, self.child_element, self.subdivision, fixed, tool_boxes=boxes)

    def _fixed_faces(self, mesh, where):
        if self.fixed_box and (self.fixed_set or self.fixed_nodes):
            raise ModelError(f"{where}: the fixed faces are given two ways (fixed_box and fixed_set); give one")
        if self.fixed_nodes or self.fixed_set:
            if not self.fixed_nodes:
                raise ModelError(f"{where}: fixed_set is resolved when the mesh file is read (fmus.build.load_config)")
            held = np.zeros(mesh.n_nodes, dtype=bool)
            held[np.array(self.fixed_nodes, dtype=np.int64)] = True
            boundary = mesh.boundary_faces()
            loops = np.array(mesh.element.face_corners)
            keep = held[mesh.cells[boundary.elements[:, None], loops[boundary.faces]]].all(axis=1)
            fixed = FaceSet(boundary.elements[keep], boundary.faces[keep])
            if not len(fixed):
                raise ModelError(f"{where}: no boundary face has all its corners in fixed_set '{self.fixed_set}': "
                                 "nothing holds the body")
            return fixed
        if len(self.fixed_box) != 2:
            raise ModelError(f"{where}: fixed_box must be two corners [[x0, y0, z0], [x1, y1, z1]] (m), or give "
                             "fixed_set")
        lo, hi = (np.array(c, dtype=float) for c in self.fixed_box)
        fixed = mesh.face_set(lambda x: np.all((x >= lo - 1e-12) & (x <= hi + 1e-12), axis=1))
        if not len(fixed):
            raise ModelError(f"{where}: no boundary face lies wholly in fixed_box {self.fixed_box}: nothing holds "
                             "the body")
        return fixed

    def _box_regions(self, mesh, where):
        centroids = mesh.nodes[mesh.cells[:, :mesh.element.n_corners]].mean(axis=1)
        regions = []
        for k, box in enumerate(self.region_boxes):
            if len(box) != 2:
                raise ModelError(f"{where}: region_boxes[{k}] must be two corners [[x0, y0, z0], [x1, y1, z1]] (m)")
            lo, hi = (np.array(c, dtype=float) for c in box)
            inside = np.flatnonzero(np.all((centroids >= lo) & (centroids <= hi), axis=1))
            if not inside.size:
                raise ModelError(f"{where}: region_boxes[{k}] {box} holds no cell centroid")
            regions.append(inside)
        return regions

    def fine_element_count(self) -> int:
        """Fine elements of the largest region."""
        if self.cells:
            return max(r.mesh.n_elements for r in self.layers().regions)
        n3 = self.subdivision**3
        return n3 * self.patch[0] * self.patch[1]

    def port_width(self, layers=None) -> int:
        """DOFs of the widest region port (3 per free shared node)."""
        layers = layers or self.layers()
        fixed = layers.parent_fixed_nodes()
        return max(3 * int((~np.isin(r.shared_nodes, fixed)).sum()) for r in layers.regions)


def _typical_edge(mesh) -> float:
    """Median length of the cells' first edges (corner 0 to 1), m."""
    return float(np.median(np.linalg.norm(mesh.nodes[mesh.cells[:, 1]] - mesh.nodes[mesh.cells[:, 0]], axis=1)))
