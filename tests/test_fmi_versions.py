"""The two builds of our units, FMI 3 (the default: one array variable per port quantity) and FMI 2
(`norton-cosim build --fmi 2`: one scalar per entry), come from one facade and run the same."""

from pathlib import Path

import numpy as np
import pytest

import ports
from orchestrator.cli import main
from orchestrator.fmi import read_variables
from orchestrator.recorders import read_signals
from orchestrator.run import run_system
from orchestrator.system import elements

ROOT = Path(__file__).resolve().parents[1]


@pytest.mark.parametrize("name", ["CoarseMesh", "FineMesh", "HapticDevice", "Cutting"])
def test_both_builds_declare_the_same_quantities(tiny, tiny2, name):
    # every FMI 3 variable is the FMI 2 build's scalars of the same name, causality and kind, in the
    # same order: the facade declares each quantity once; only the FMI 3 build has the region port's
    # pipelining data (n x n arrays, for an overlapped coarse mesh: docs/design.md)
    pipelining = {ports.region(q) for q in ports.PIPELINED}
    fmi3 = [(e, v.causality, v.type) for v in read_variables(tiny[name]) if v.causality != "independent"
            and v.name not in pipelining for e in elements(v)]
    fmi2 = [(v.name, v.causality, v.type) for v in read_variables(tiny2[name])]
    assert fmi3 == fmi2
    given = {v.name for v in read_variables(tiny[name])} & pipelining
    assert given == (pipelining if name in ("CoarseMesh", "FineMesh", "Cutting") else set())
    arrays = [v for v in read_variables(tiny[name]) if v.shape]
    assert arrays and all(len(v.shape) in (1, 2) for v in arrays)


def test_the_paper_body_ports_are_one_variable_each(paper):
    v = {x.name: x for x in read_variables(paper["FineMesh"])}
    n = v["region.f_eq0"].shape[0]
    assert n == 135 and v["region.Z"].shape == (n, n) and v["tool.Z"].shape == (3, 3)
    assert len(v) < 70  # against 38,000 scalars in the FMI 2 build


def _palpation(fmus, folder: Path) -> Path:
    text = (ROOT / "models" / "systems" / "palpation.toml").read_text()
    for name, path in fmus.items():
        text = text.replace(f'"../../fmus/build/{name}.fmu"', f'"{path}"')
    folder.mkdir()
    path = folder / "palpation.toml"
    path.write_text(text)
    return path


def test_fmi3_and_fmi2_runs_of_palpation_give_the_same_signals_and_fields(paper, paper2, tmp_path):
    runs = {}
    for build, fmus in (("fmi3", paper), ("fmi2", paper2)):
        runs[build] = run_system(_palpation(fmus, tmp_path / build), out=tmp_path / f"{build}-run", progress=False)
    (h3, d3), (h2, d2) = read_signals(runs["fmi3"] / "signals.csv"), read_signals(runs["fmi2"] / "signals.csv")
    assert h3 == h2 and d3.shape == d2.shape and d3.shape[0] == 601
    force = d3[:, h3.index("device.rendered_force[3]")]
    assert force.max() > 0.03  # N: it pressed, and the slide crossed into the second region
    assert set(d3[:, h3.index("coarse.active_region")]) >= {0.0, 1.0}
    np.testing.assert_allclose(d3, d2, rtol=0, atol=1e-12)
    for field in ("coarse.field.u", "fine0.field.u", "fine1.field.u"):
        a, b = (np.load(runs[k] / "fields" / f"{field}.npz") for k in ("fmi3", "fmi2"))
        assert a["values"].shape == b["values"].shape
        np.testing.assert_allclose(a["values"], b["values"], rtol=0, atol=1e-12, equal_nan=True)


def test_build_writes_fmi3_by_default_and_fmi2_when_asked(tmp_path, capsys):
    import zipfile
    from xml.etree import ElementTree as ET

    config = tmp_path / "tiny.toml"
    from tests.test_fmus import TINY

    config.write_text(TINY)
    for args, version in (([], "3.0"), (["--fmi", "2"], "2.0")):
        out = tmp_path / f"out{version}"
        assert main(["build", "--config", str(config), "--out", str(out), *args]) == 0
        assert "HapticDevice.fmu: conforms" in capsys.readouterr().out  # validated, zero problems
        with zipfile.ZipFile(out / "HapticDevice.fmu") as z:
            assert ET.fromstring(z.read("modelDescription.xml")).get("fmiVersion") == version


def test_a_slave_is_of_its_fmus_version_class(tiny, tiny2):
    from orchestrator.fmi import Fmi2Slave, Fmi3Slave, FmuSlave

    three, two = FmuSlave(tiny["HapticDevice"], "three"), FmuSlave(tiny2["HapticDevice"], "two")
    try:
        assert type(three) is Fmi3Slave and type(two) is Fmi2Slave and isinstance(two, FmuSlave)
        assert three.fixed_internal_step == 0.00025 and two.fixed_internal_step is None  # FMI 3 declares it
    finally:
        three.terminate()
        two.terminate()
