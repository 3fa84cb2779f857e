"""Everything that touches fmpy: reading and validating FMUs (files), loading their libraries safely
(library), and the slave adapter for FMI 2 and FMI 3 (slave).

This is the only package of the orchestrator that imports fmpy.
"""

from orchestrator.fmi.files import (CALLS, DISCARD, ERROR, FATAL, KINDS, WARNING, Variable, binary_problem,
                                    binary_value, kind, model_description, read_dependencies, read_variables,
                                    shape_of, stale_sources, unit_of, unsupported, validate)
from orchestrator.fmi.library import free_and_unload, hold_pythonfmu_library, library_path
from orchestrator.fmi.slave import Fmi2Slave, Fmi3Slave, FmuSlave

__all__ = ["CALLS", "DISCARD", "ERROR", "FATAL", "Fmi2Slave", "Fmi3Slave", "FmuSlave", "KINDS", "Variable", "WARNING", "binary_problem",
           "binary_value", "free_and_unload", "hold_pythonfmu_library", "kind", "library_path", "model_description",
           "read_dependencies", "read_variables", "shape_of", "stale_sources", "unit_of", "unsupported", "validate"]
