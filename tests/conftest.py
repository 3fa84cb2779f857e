import numpy as np
import pytest

from models.fe import ELEMENTS

ELEMENT_NAMES = list(ELEMENTS)


@pytest.fixture
def rng():
    return np.random.default_rng(20261212)


def _tiny_fmus(tmp_path_factory, fmi):
    from fmus.build import build_all, load_config
    from tests.test_fmus import TINY

    folder = tmp_path_factory.mktemp(f"fmus{fmi}")
    config_file = folder / "tiny.toml"
    config_file.write_text(TINY)
    paths = build_all(load_config(config_file), folder / "build", progress=lambda *_: None, fmi=fmi)
    return {p.stem: p for p in paths}


@pytest.fixture(scope="session")
def tiny(tmp_path_factory):
    """The four FMUs of the tiny body (tests/test_fmus.py's TINY), built once per test session: FMI 3,
    the default build."""
    return _tiny_fmus(tmp_path_factory, 3)


@pytest.fixture(scope="session")
def tiny2(tmp_path_factory):
    """The same four FMUs built for FMI 2 (`norton-cosim build --fmi 2`: scalar ports, for libcosim)."""
    return _tiny_fmus(tmp_path_factory, 2)


@pytest.fixture(scope="session")
def paper(tmp_path_factory):
    """The four FMUs of the default body (the paper's), built once per test session, not validated."""
    from fmus.build import build_all, load_config

    folder = tmp_path_factory.mktemp("paper_fmus")
    paths = build_all(load_config(None), folder, progress=lambda *_: None)
    return {p.stem: p for p in paths}


@pytest.fixture(scope="session")
def paper2(tmp_path_factory):
    """The default body's four FMUs built for FMI 2, not validated."""
    from fmus.build import build_all, load_config

    folder = tmp_path_factory.mktemp("paper_fmus2")
    paths = build_all(load_config(None), folder, progress=lambda *_: None, fmi=2)
    return {p.stem: p for p in paths}
