"""FineMesh FMU: consumer of `region`, provider of `tool` (thin facade over models.units.fine)."""

import fmus

fmus.use_packages_beside(__file__)  # before anything else from models/ or fmus/

from pythonfmu import DefaultExperiment  # noqa: E402

# pythonfmu's loader finds the model class by the text "class NAME(Fmi2Slave):", so the shared base
# goes by that name here.
from fmus.child_facade import ChildMesh as Fmi2Slave  # noqa: E402
from fmus.facade import FMU_FACTORIZATION  # noqa: E402
from models.units.fine import FineUnit  # noqa: E402


class FineMesh(Fmi2Slave):
    """One child region's fine mesh (parameter region_index)."""

    description = "Fine child mesh: consumer of the region port, provider of the tool port"
    default_experiment = DefaultExperiment(start_time=0.0, stop_time=1.0, step_size=1e-3)

    def make_unit(self, layers, material, damping):
        return FineUnit(layers, material, damping, self.step_size, self.region_index, self.width,
                        method=FMU_FACTORIZATION, precision=self.precision,
                        dissipation=self.numerical_damping)
