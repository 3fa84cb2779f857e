"""Cutting: drop-in for FineMesh whose blade removes the elements it presses through.

FMI-version free: fmus/build.py joins it with fmus/fmi3.py's base (the default) or fmus/fmi2.py's.
"""

import numpy as np

from fmus.child_facade import ChildMesh
from fmus.facade import FMU_FACTORIZATION, OUTPUT, PARAMETER, Integer
from models.units.cutting import CuttingUnit


class Cutting(ChildMesh):
    """A child region that can be cut: same ports as FineMesh."""

    description = "Cutting unit: a fine child mesh with a blade; same ports as FineMesh"
    experiment = (0.0, 1.0, 1e-3)

    def more_variables(self, ports):
        self.cut_force, self.cut_count = 0.02, 0
        self.n_fine = self.config.fine_element_count()
        self.removed = np.zeros(self.n_fine)
        ports.scalar("cut_force", self, "cut_force", PARAMETER, description="blade force that cuts, N", low=0.0)
        ports.scalar("cut.count", self, "cut_count", OUTPUT, kind=Integer, description="fine elements removed")
        # field.<name> with one entry per cell of the field's mesh: recorded with field.u as cell data
        ports.vector("field.removed", self, "removed", self.n_fine, OUTPUT,
                     description="1 for each fine element the blade removed (the field mesh's cell order)")

    def check_parameters(self) -> list[str]:
        problems = super().check_parameters()
        if not self.cut_force > 0:
            problems.append(f"cut_force must be positive, got {self.cut_force} N")
        return problems

    def make_unit(self, layers, material, damping, region):
        return CuttingUnit(layers, material, damping, self.step_size, region, self.width,
                           method=FMU_FACTORIZATION, cut_force=self.cut_force, precision=self.precision,
                           dissipation=self.numerical_damping)

    def publish_more(self):
        self.removed[:] = self.unit.removed
        self.cut_count = self.unit.cut_count
