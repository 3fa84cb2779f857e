"""Build configuration of the body: what fixes the mesh topology and so the FMUs' port sizes."""

from dataclasses import asdict, dataclass

import numpy as np

from models.errors import ModelError
from models.fe import box_mesh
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

    def layers(self) -> MultiLayerMesh:
        mesh = box_mesh(self.element, *self.divisions, size=self.size)
        fixed = mesh.face_set(lambda x: np.isclose(x[:, 2], 0.0))
        regions = top_patches(mesh, patch=self.patch, origin_elements=[tuple(o) for o in self.region_origins])
        return MultiLayerMesh(mesh, regions, self.child_element, self.subdivision, fixed)

    def fine_element_count(self) -> int:
        """Fine elements of the largest region."""
        n3 = self.subdivision**3
        return n3 * self.patch[0] * self.patch[1]

    def port_width(self, layers=None) -> int:
        """DOFs of the widest region port (3 per free shared node)."""
        layers = layers or self.layers()
        fixed = layers.parent_fixed_nodes()
        return max(3 * int((~np.isin(r.shared_nodes, fixed)).sum()) for r in layers.regions)
