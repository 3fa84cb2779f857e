import fcntl
import os
import shutil
from pathlib import Path

import numpy as np
import pytest
from threadpoolctl import threadpool_limits

from models.fe import ELEMENTS

# pythonfmu's builders before any FMU loads: a loaded FMU puts its resources folder, with its own copy of
# pythonfmu's Python files but no binaries, on the path (fmus.build._check_builder)
import pythonfmu.builder  # noqa: E402,F401
import pythonfmu3.builder  # noqa: E402,F401

# BLAS on one thread in every test process: the suite runs on both cores (pytest-xdist), and a BLAS
# thread per core in each would oversubscribe them (runs pin themselves so too; tests/test_run.py
# checks that with more threads allowed)
_ONE_BLAS_THREAD = threadpool_limits(limits=1)

ELEMENT_NAMES = list(ELEMENTS)


@pytest.fixture(autouse=True, scope="session")
def _basis_cache(tmp_path_factory):
    """The reduced bases of a test run in its own folder (models.reduction), not in the user's cache; the
    FMUs and worker processes the tests start inherit it."""
    from models.reduction import CACHE_ENV

    if CACHE_ENV not in os.environ:
        os.environ[CACHE_ENV] = str(tmp_path_factory.mktemp("basis-cache"))
    yield


@pytest.fixture
def rng():
    return np.random.default_rng(20261212)


def built_once(tmp_path_factory, name: str, build) -> Path:
    """A folder ``build(folder)`` fills, made once per test run and shared by every pytest-xdist worker.

    The first worker to ask builds under an exclusive lock; the others wait on it and reuse the folder. A
    failed build leaves no mark, so the next worker tries again (and fails with its own traceback).
    """
    base = tmp_path_factory.getbasetemp()
    shared = base.parent if os.environ.get("PYTEST_XDIST_WORKER") else base  # one run's workers share it
    folder = shared / f"built-{name}"
    with open(shared / f"built-{name}.lock", "w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        try:
            if not (folder / ".done").exists():
                shutil.rmtree(folder, ignore_errors=True)
                folder.mkdir()
                build(folder)
                (folder / ".done").touch()
        finally:
            fcntl.flock(lock, fcntl.LOCK_UN)
    return folder


def _fmus(tmp_path_factory, name, config_text, fmi):
    """The four FMUs of a body (``config_text`` a build configuration; None: the paper's), by unit name."""
    from fmus.build import build_all, load_config

    def build(folder):
        config = None
        if config_text is not None:
            config = folder / "body.toml"
            config.write_text(config_text)
        build_all(load_config(config), folder / "build", progress=lambda *_: None, fmi=fmi)

    folder = built_once(tmp_path_factory, name, build)
    return {p.stem: p for p in sorted((folder / "build").glob("*.fmu"))}


@pytest.fixture(scope="session")
def tiny(tmp_path_factory):
    """The four FMUs of the tiny body (tests/test_fmus.py's TINY), built once per test run: FMI 3, the
    default build."""
    from tests.test_fmus import TINY

    return _fmus(tmp_path_factory, "tiny3", TINY, 3)


@pytest.fixture(scope="session")
def tiny2(tmp_path_factory):
    """The same four FMUs built for FMI 2 (`norton-cosim build --fmi 2`: scalar ports, for libcosim)."""
    from tests.test_fmus import TINY

    return _fmus(tmp_path_factory, "tiny2", TINY, 2)


PRESS_DEVICE = Path(__file__).resolve().parents[1] / "examples" / "units" / "press_device.py"


@pytest.fixture(scope="session")
def press_device(tmp_path_factory):
    """examples/units/press_device.py built as an FMU (pythonfmu3, with its state), once per test run."""
    from pythonfmu3.builder import FmuBuilder

    def build(folder):
        FmuBuilder.build_FMU(PRESS_DEVICE, dest=folder, canGetAndSetFMUState=True)

    return built_once(tmp_path_factory, "press-device", build) / "PressDevice.fmu"


SPRING_BODY = PRESS_DEVICE.parent / "spring_body.py"


@pytest.fixture(scope="session")
def spring_body(tmp_path_factory):
    """examples/units/spring_body.py built as an FMU (pythonfmu3, with its state), once per test run."""
    from pythonfmu3.builder import FmuBuilder

    def build(folder):
        FmuBuilder.build_FMU(SPRING_BODY, dest=folder, canGetAndSetFMUState=True)

    return built_once(tmp_path_factory, "spring-body", build) / "SpringBody.fmu"


@pytest.fixture(scope="session")
def paper(tmp_path_factory):
    """The four FMUs of the default body (the paper's), built once per test run, not validated."""
    return _fmus(tmp_path_factory, "paper3", None, 3)


@pytest.fixture(scope="session")
def organ_fmus(tmp_path_factory):
    """models/bodies/organ.toml's CoarseMesh, FineMesh and HapticDevice (its gmsh mesh made at build),
    built once per test run; skipped where gmsh does not load."""
    pytest.importorskip("gmsh", reason="gmsh (a test extra) does not load here; .ci/run installs the libraries it links")
    from fmus.build import build_all, load_config

    def build(folder):
        config = load_config(Path(__file__).resolve().parents[1] / "models" / "bodies" / "organ.toml")
        build_all(config, folder, names=["CoarseMesh", "FineMesh", "HapticDevice"], progress=lambda *_: None)

    return built_once(tmp_path_factory, "organ", build)


@pytest.fixture(scope="session")
def paper2(tmp_path_factory):
    """The default body's four FMUs built for FMI 2, not validated."""
    return _fmus(tmp_path_factory, "paper2", None, 2)
