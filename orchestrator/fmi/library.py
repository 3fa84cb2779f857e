"""Loading and unloading an FMU's library safely in one process: where fmpy loads it from, pythonfmu's
library held once per process, the instance freed and the library unloaded once."""

from pathlib import Path

from orchestrator.fmi.files import fmi3_platform, model_description


def free_and_unload(fmu):
    """Free fmpy's instance ``fmu`` and unload its library, once, while Python is fully alive.

    Not fmpy's freeInstance followed by freeLibrary: freeInstance unloads the library itself, and a
    second dlclose of the same handle reads glibc's freed record of it (valgrind: "Invalid read" in
    _dl_close). With that and the fault hold_pythonfmu_library avoids, a process that had run the
    three paper-size FMUs aborted at exit in 9 runs of 9 ("corrupted double-linked list").
    Between the two, collect: an exception a pythonfmu unit raised leaves cycles (traceback, frames)
    that reach into its library, and collecting them after the unload crashed the process (seen
    before the double unload was found, so perhaps its doing; kept, it costs one collection). The
    exception pythonfmu printed (PyErr_Print) also stays in sys.last_* until the next one."""
    import gc
    import sys

    free = fmu.fmi3FreeInstance if hasattr(fmu, "fmi3FreeInstance") else fmu.fmi2FreeInstance
    free(fmu.component)
    sys.last_type = sys.last_value = sys.last_traceback = None
    gc.collect()
    fmu.freeLibrary()



_HELD = {}  # content digest -> the loaded copy that keeps pythonfmu's process-wide symbols


def library_path(unzipdir, md) -> Path:
    """Where fmpy loads the co-simulation library of the FMU extracted at ``unzipdir`` from."""
    from fmpy import platform, sharedLibraryExtension

    folder = fmi3_platform() if md.fmiVersion.startswith("3") else platform
    return Path(unzipdir, "binaries", folder, md.coSimulation.modelIdentifier + sharedLibraryExtension)


def hold_pythonfmu_library(library) -> bool:
    """Before an FMU built by pythonfmu loads its ``library``: load once per process a private copy of
    that library that never holds an instance, so that copy, and not the FMU's, is the one left at exit.
    ``library``: the library file, or an FMU archive (its co-simulation library for this platform), as
    a script that runs our FMUs in another master in-process would call it before loading them.

    Why: the library defines "unique" symbols (std::regex's), and glibc never unloads the first library
    that defines one: dlclose leaves it mapped until the process exits. At exit pythonfmu's static
    shared_ptr to its interpreter guard is destroyed before the library's destructor function assigns
    it null, which writes to the freed guard (valgrind: "Invalid read" in finalizePythonInterpreter
    from _dl_fini, on a block freed in __run_exit_handlers): a process that had run the three FMUs
    aborted at exit ("free(): corrupted unsorted chunks") in 1 run of 6, in none of 150 with this. A
    copy that never made an instance has a null pointer there, which is harmless; the FMUs' own
    libraries, no longer first, are unloaded by dlclose in the right order while Python is alive.
    Any other FMU: nothing. Returns whether the library is pythonfmu's."""
    import hashlib
    import tempfile
    import zipfile
    from ctypes import CDLL

    from fmpy import sharedLibraryExtension

    try:
        if zipfile.is_zipfile(library):
            with zipfile.ZipFile(library) as z:
                data = z.read(library_path("", model_description(library)).as_posix())
        else:
            data = Path(library).read_bytes()
    except (OSError, KeyError):
        return False  # no library for this platform: whoever loads the FMU reports it
    if b"finalizePythonInterpreter" not in data:
        return False
    digest = hashlib.sha256(data).hexdigest()
    if digest not in _HELD:
        copy = Path(tempfile.mkdtemp(prefix="norton-cosim-held-")) / f"held{sharedLibraryExtension}"
        copy.write_bytes(data)
        _HELD[digest] = CDLL(str(copy))
        copy.unlink()  # the mapping stays; no file is left behind
        copy.parent.rmdir()
    return True


