"""fmpy's simulate_fmu for tests, with the FMU's library unloaded afterwards.

simulate_fmu leaves an instance it was given to its caller; this one frees it and unloads its library
once, while Python is alive, having first loaded the copy that keeps a pythonfmu library from being the
one left at exit (orchestrator.fmi.hold_pythonfmu_library, free_and_unload: docs/design.md, "Processes at exit").
"""

import shutil

from orchestrator.fmi import free_and_unload, hold_pythonfmu_library, library_path


def simulate_and_unload(fmu_path, **kwargs):
    from fmpy import extract, read_model_description, simulate_fmu
    from fmpy.simulation import instantiate_fmu

    unzipdir = extract(str(fmu_path))
    md = read_model_description(unzipdir)
    hold_pythonfmu_library(library_path(unzipdir, md))
    fmu = instantiate_fmu(unzipdir, md, fmi_type="CoSimulation")
    try:
        return simulate_fmu(unzipdir, fmu_instance=fmu, model_description=md, **kwargs)
    finally:
        free_and_unload(fmu)
        shutil.rmtree(unzipdir, ignore_errors=True)
