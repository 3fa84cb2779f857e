"""Other tools' FMUs in our master: an FMI 3 FMU made with pythonfmu3, an FMI 2 one made with pythonfmu,
and an FMI 2 FMU written in C and compiled here (no Python inside: as another tool would export one).

    osc (FMI 3, damped oscillator) --x--> integ (FMI 2, integrator);   osc --x--> lag (FMI 2, C)

Each alone through `norton-cosim run` equals fmpy.simulate_fmu on the same FMU; the pairs run too and
equal the same pair stepped by hand.
"""

import csv
from pathlib import Path

import numpy as np
import pytest

from orchestrator.cli import main
from orchestrator.fmi import FmuSlave, read_variables
from tests.fmu_tools import simulate_and_unload

SOURCES = Path(__file__).parent / "fmu_sources"
H, STOP = 0.01, 1.0


def build_c_fmu(folder: Path) -> Path:
    """tests/fmu_sources/lag_c compiled with the system's C compiler against fmpy's FMI 2 headers."""
    import shutil
    import subprocess
    import zipfile

    import fmpy

    if shutil.which("cc") is None:
        pytest.skip("no C compiler to build the C FMU")
    source = SOURCES / "lag_c"
    library = folder / "Lag.so"
    subprocess.run(["cc", "-shared", "-fPIC", "-O2", "-I", str(Path(fmpy.__file__).parent / "c-code"),
                    str(source / "lag.c"), "-o", str(library), "-lm"], check=True, capture_output=True)
    fmu = folder / "Lag.fmu"
    with zipfile.ZipFile(fmu, "w") as z:
        z.write(source / "modelDescription.xml", "modelDescription.xml")
        z.write(library, "binaries/linux64/Lag.so")
    return fmu


@pytest.fixture(scope="session")
def third_party(tmp_path_factory):
    from pythonfmu.builder import FmuBuilder as Builder2
    from pythonfmu3.builder import FmuBuilder as Builder3

    folder = tmp_path_factory.mktemp("third_party")
    return {"osc": Path(Builder3.build_FMU(SOURCES / "oscillator3.py", dest=folder)),
            "stopper": Path(Builder3.build_FMU(SOURCES / "stopper3.py", dest=folder)),
            "integ": Path(Builder2.build_FMU(SOURCES / "integrator2.py", dest=folder)),
            "lag": build_c_fmu(folder)}


def read_signals(folder):
    with open(Path(folder) / "signals.csv") as f:
        rows = list(csv.reader(f))
    return rows[0], np.array(rows[1:], dtype=float)


def run_cli(tmp_path, text, name="system"):
    path = tmp_path / f"{name}.toml"
    path.write_text(text)
    out = tmp_path / f"{name}-run"
    assert main(["run", str(path), "--out", str(out)]) == 0
    return read_signals(out)


def osc_feeding(third_party, other, parameters=""):
    """A description: the FMI 3 oscillator (unforced) feeding its x to ``other``'s u; records osc.x and other.y."""
    extra = f"parameters = {{ {parameters} }}\n" if parameters else ""
    return f"""
stop_time = {STOP}
output_interval = {H}
[units.osc]
fmu = "{third_party['osc']}"
step = {H}
parameters = {{ F = 0.0 }}
[units.{other}]
fmu = "{third_party[other]}"
step = {H}
{extra}[[connections]]
signal = ["osc.x", "{other}.u"]
[record]
signals = ["osc.x", "{other}.y"]
"""


def test_fmi3_variables_read_as_fmi2_kinds(third_party):
    kinds = {v.name: (v.type, v.causality) for v in read_variables(third_party["osc"])}
    assert kinds["x"] == ("Real", "output") and kinds["F"] == ("Real", "input") and kinds["k"][1] == "parameter"


def test_fmi3_fmu_alone_equals_simulate_fmu(third_party, tmp_path):
    header, ours = run_cli(tmp_path, f"""
stop_time = {STOP}
output_interval = {H}
[units.osc]
fmu = "{third_party['osc']}"
step = {H}
parameters = {{ k = 25.0, F = 0.0 }}
[record]
signals = ["osc.x", "osc.v"]
""")
    ref = simulate_and_unload(third_party["osc"], stop_time=STOP, output_interval=H, start_values={"k": 25.0})
    assert header[1:] == ["osc.x", "osc.v"]
    np.testing.assert_allclose(ours[:, 0], ref["time"], atol=1e-12)
    np.testing.assert_allclose(ours[:, 1], ref["x"], rtol=0, atol=1e-12)
    np.testing.assert_allclose(ours[:, 2], ref["v"], rtol=0, atol=1e-12)
    assert np.ptp(ours[:, 1]) > 0.5  # it oscillated


def test_fmi3_and_fmi2_units_joined_by_a_signal(third_party, tmp_path):
    _, ours = run_cli(tmp_path, osc_feeding(third_party, "integ", "y0 = 0.5"))
    # the same pair by hand: equal rates step in the description's order, and the integrator reads the x
    # the oscillator has just reached (Gauss-Seidel)
    osc, integ = FmuSlave(third_party["osc"], "osc"), FmuSlave(third_party["integ"], "integ", {"y0": 0.5})
    try:
        osc.setup(0.0)
        integ.setup(0.0)
        ref = [(osc.get(["x"])["x"], integ.get(["y"])["y"])]
        for n in range(round(STOP / H)):
            osc.do_step(n * H, H)
            integ.set({"u": osc.get(["x"])["x"]})
            integ.do_step(n * H, H)
            ref.append((osc.get(["x"])["x"], integ.get(["y"])["y"]))
    finally:
        osc.terminate()
        integ.terminate()
    ref = np.array(ref)
    np.testing.assert_allclose(ours[:, 1:], ref, rtol=0, atol=1e-12)
    assert np.ptp(ours[:, 2]) > 0.05  # the integrator moved


def test_c_fmu_alone_and_fed_by_the_fmi3_unit(third_party, tmp_path):
    header, alone = run_cli(tmp_path, f"""
stop_time = {STOP}
output_interval = {H}
[units.lag]
fmu = "{third_party['lag']}"
step = {H}
parameters = {{ tau = 0.2, y0 = 1.0, u = 0.0 }}
[record]
signals = ["lag.y"]
""", name="alone")
    ref = simulate_and_unload(third_party["lag"], stop_time=STOP, output_interval=H,
                              start_values={"tau": 0.2, "y0": 1.0})
    np.testing.assert_allclose(alone[:, 1], ref["y"], rtol=0, atol=1e-12)
    np.testing.assert_allclose(alone[-1, 1], np.exp(-STOP / 0.2), rtol=1e-9)  # the exact decay
    _, pair = run_cli(tmp_path, osc_feeding(third_party, "lag"), name="pair")
    x, y = pair[:, 1], pair[:, 2]
    a = np.exp(-H / 0.1)  # tau's start value
    np.testing.assert_allclose(y[1:], a * y[:-1] + (1 - a) * x[1:], rtol=0, atol=1e-12)  # Gauss-Seidel in order


def test_a_python_units_calls_keep_the_gil_and_a_c_units_release_it(third_party):
    # pythonfmu takes the GIL for all of every call: ctypes releasing it first only costs a hand-over
    # (orchestrator.fmi.FmuSlave._function). A C unit computes without Python: other threads may run.
    import ctypes

    kept = {}
    for name in ("integ", "lag"):
        slave = FmuSlave(third_party[name], name)
        try:
            slave.setup()
            kept[name] = {f: bool(slave._function(f)._flags_ & ctypes._FUNCFLAG_PYTHONAPI)
                          for f in ("fmi2DoStep", "fmi2GetReal", "fmi2SetReal", "fmi2GetInteger")}
            get = slave.getter("Real", [slave.variables["y"].valueReference])
            before = get()
            slave.setter("Real", [slave.variables["u"].valueReference])([1.0])
            slave.do_step(0.0, H)
            assert get()[0] > before[0]  # set, stepped and read through those functions
        finally:
            slave.terminate()
    assert all(kept["integ"].values()) and not any(kept["lag"].values())


def test_a_unit_that_asks_to_end_the_simulation_ends_the_run_normally(third_party, tmp_path, capsys):
    """FMI 3 terminateSimulation from doStep: exit 0, the last row recorded (at the time it asked, off
    the output grid), a message naming the unit and the time; its String output written as text."""
    import json

    text = osc_feeding(third_party, "integ").replace(f"stop_time = {STOP}", "stop_time = 1.0").replace(
        "output_interval = {H}".format(H=H), "output_interval = 0.1") + f"""
[units.stop]
fmu = "{third_party['stopper']}"
step = 0.05
parameters = {{ stop_at = 0.55 }}
"""
    text = text.replace('signals = ["osc.x", "integ.y"]', 'signals = ["osc.x", "stop.y", "stop.phase"]')
    path = tmp_path / "stopping.toml"
    path.write_text(text)
    out = tmp_path / "stopping-run"
    assert main(["run", str(path), "--out", str(out)]) == 0
    assert "unit stop asked to end the simulation at t = 0.55 s: the run ended there" in capsys.readouterr().err
    with open(out / "signals.csv") as f:
        rows = list(csv.reader(f))
    header, last = rows[0], rows[-1]
    assert float(last[0]) == pytest.approx(0.55) and float(rows[-2][0]) == pytest.approx(0.5)
    assert last[header.index("stop.phase")] == "done" and rows[-2][header.index("stop.phase")] == "running"
    timing = json.loads((out / "timing.json").read_text())
    assert timing["ended_by"] == {"unit": "stop", "time": pytest.approx(0.55)}
    assert timing["simulated_seconds"] == pytest.approx(0.55)


def test_an_fmi2_unit_that_asks_to_end_the_simulation_ends_the_run_normally(third_party, tmp_path, capsys):
    """FMI 2: fmi2Discard from fmi2DoStep with fmi2GetBooleanStatus(fmi2Terminated) true (the C unit's
    stop_at): exit 0, the last row recorded, a message naming the unit and the time."""
    text = osc_feeding(third_party, "lag", parameters="stop_at = 0.37").replace("output_interval = {H}".format(H=H),
                                                                             "output_interval = 0.1")
    path = tmp_path / "stopping.toml"
    path.write_text(text)
    out = tmp_path / "stopping-run"
    assert main(["run", str(path), "--out", str(out)]) == 0
    assert "unit lag asked to end the simulation at t = 0.37 s: the run ended there" in capsys.readouterr().err
    header, data = read_signals(out)
    assert data[-1, 0] == pytest.approx(0.37) and data[-2, 0] == pytest.approx(0.3)
    assert np.isfinite(data[-1]).all()


CLOCKED = """<?xml version="1.0" encoding="UTF-8"?>
<fmiModelDescription fmiVersion="3.0" modelName="Clocked" instantiationToken="{00000000-0000-0000-0000-000000000001}">
  <CoSimulation modelIdentifier="Clocked"/>
  <ModelVariables>
    <Clock name="tick" valueReference="1" causality="input" variability="discrete" intervalVariability="constant"
           intervalDecimal="0.1"/>
    <Float64 name="y" valueReference="2" causality="output" variability="discrete" clocks="1"/>
  </ModelVariables>
  <ModelStructure><Output valueReference="2"/></ModelStructure>
</fmiModelDescription>
"""


def test_an_fmu_with_clocks_is_refused_with_a_clear_message(tmp_path, capsys):
    import zipfile

    fmu = tmp_path / "Clocked.fmu"
    with zipfile.ZipFile(fmu, "w") as z:
        z.writestr("modelDescription.xml", CLOCKED)
    path = tmp_path / "clocked.toml"
    path.write_text(f'stop_time = 1.0\n[units.c]\nfmu = "{fmu}"\nstep = 0.1\nparameters = {{ tick = 1.0 }}\n')
    assert main(["run", str(path), "--check-only"]) == 2
    err = capsys.readouterr().err
    assert "unit c: Clocked.fmu has clocks (tick): FMI 3 clocked co-simulation is not supported by this master" in err
