"""Build configuration of the body: what fixes the mesh topology and so the FMUs' port sizes: a
structured block, or a mesh read from a file with its fixed faces and child regions given by boxes."""

from dataclasses import asdict, dataclass

import numpy as np

from models.errors import ModelError
from models.fe import Mesh, box_mesh
from models.multilayer import MultiLayerMesh
from models.regions import top_patches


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
    # configuration an FMU carries is the body): the boundary faces wholly inside ``fixed_box`` are
    # fixed, and each of ``region_boxes`` is a child region of the cells whose centroids lie in it.
    # Boxes are ((x0, y0, z0), (x1, y1, z1)), m.
    mesh: str = ""
    nodes: tuple = ()
    cells: tuple = ()
    fixed_box: tuple = ()
    region_boxes: tuple = ()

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
        return len(self.region_boxes) if self.cells else len(self.region_origins)

    def layers(self) -> MultiLayerMesh:
        if self.cells:
            return self._file_layers()
        mesh = box_mesh(self.element, *self.divisions, size=self.size)
        fixed = mesh.face_set(lambda x: np.isclose(x[:, 2], 0.0))
        regions = top_patches(mesh, patch=self.patch, origin_elements=[tuple(o) for o in self.region_origins])
        return MultiLayerMesh(mesh, regions, self.child_element, self.subdivision, fixed)

    def _file_layers(self) -> MultiLayerMesh:
        mesh = Mesh(np.array(self.nodes, dtype=float), np.array(self.cells, dtype=np.int64), self.element)
        where = f"{self.mesh or 'the mesh'}"
        if len(self.fixed_box) != 2:
            raise ModelError(f"{where}: fixed_box must be two corners [[x0, y0, z0], [x1, y1, z1]] (m)")
        lo, hi = (np.array(c, dtype=float) for c in self.fixed_box)
        fixed = mesh.face_set(lambda x: np.all((x >= lo - 1e-12) & (x <= hi + 1e-12), axis=1))
        if not len(fixed):
            raise ModelError(f"{where}: no boundary face lies wholly in fixed_box {self.fixed_box}: nothing holds "
                             "the body")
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
        if not regions:
            raise ModelError(f"{where}: give at least one child region (region_boxes)")
        return MultiLayerMesh(mesh, regions, self.child_element, self.subdivision, fixed)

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
