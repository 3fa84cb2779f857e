"""fmpy's simulate_fmu for tests, with the FMU's library unloaded afterwards.

simulate_fmu frees the instance but leaves the shared library loaded until the process exits, and a
pythonfmu library torn down after Python has finalized can corrupt the heap at exit (why
orchestrator.fmi.FmuSlave unloads its FMUs while Python is alive).
"""

import gc
import shutil


def simulate_and_unload(fmu_path, **kwargs):
    from fmpy import extract, read_model_description, simulate_fmu
    from fmpy.simulation import instantiate_fmu

    unzipdir = extract(str(fmu_path))
    md = read_model_description(unzipdir)
    fmu = instantiate_fmu(unzipdir, md, fmi_type="CoSimulation")
    try:
        return simulate_fmu(unzipdir, fmu_instance=fmu, model_description=md, **kwargs)
    finally:
        fmu.freeInstance()
        gc.collect()
        fmu.freeLibrary()
        shutil.rmtree(unzipdir, ignore_errors=True)
