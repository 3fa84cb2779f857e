"""FineMesh: consumer of `region`, provider of `tool` (thin facade over models.units.fine).

FMI-version free: fmus/build.py joins it with fmus/fmi3.py's base (the default) or fmus/fmi2.py's.
"""

from fmus.child_facade import ChildMesh
from fmus.facade import FMU_FACTORIZATION
from models.units.fine import FineUnit


class FineMesh(ChildMesh):
    """One child region's fine mesh (parameter region_index)."""

    description = "Fine child mesh: consumer of the region port, provider of the tool port"
    experiment = (0.0, 1.0, 1e-3)

    def make_unit(self, layers, material, damping, region):
        return FineUnit(layers, material, damping, self.step_size, region, self.width,
                        method=FMU_FACTORIZATION, precision=self.precision,
                        dissipation=self.numerical_damping)
