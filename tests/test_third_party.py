"""Other tools' FMUs in our master: an FMI 3 FMU made with pythonfmu3, an FMI 2 one made with pythonfmu,
and FMUs written in C and compiled here (no Python inside: as another tool would export one): an FMI 2
lag, and an FMI 3 unit with every FMI 3 type (tests/fmu_sources/types_c: arrays, a matrix, an array
sized by a structural parameter, Float32, Int8 to UInt64, Boolean, String, Binary, Enumeration).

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


def build_c_fmu(folder: Path, source="lag_c", model="Lag", platform="linux64") -> Path:
    """tests/fmu_sources/<source> compiled with the system's C compiler against fmpy's FMI headers;
    ``platform``: the binaries folder (FMI 2 linux64, FMI 3 x86_64-linux)."""
    import shutil
    import subprocess
    import zipfile

    import fmpy

    if shutil.which("cc") is None:
        pytest.skip("no C compiler to build the C FMU")
    source = SOURCES / source
    library = folder / f"{model}.so"
    subprocess.run(["cc", "-shared", "-fPIC", "-O2", "-I", str(Path(fmpy.__file__).parent / "c-code"),
                    *map(str, source.glob("*.c")), "-o", str(library), "-lm"], check=True, capture_output=True)
    fmu = folder / f"{model}.fmu"
    with zipfile.ZipFile(fmu, "w") as z:
        z.write(source / "modelDescription.xml", "modelDescription.xml")
        z.write(library, f"binaries/{platform}/{model}.so")
    return fmu


@pytest.fixture(scope="session")
def third_party(tmp_path_factory):
    from pythonfmu.builder import FmuBuilder as Builder2
    from pythonfmu3.builder import FmuBuilder as Builder3

    folder = tmp_path_factory.mktemp("third_party")
    return {"osc": Path(Builder3.build_FMU(SOURCES / "oscillator3.py", dest=folder)),
            "stopper": Path(Builder3.build_FMU(SOURCES / "stopper3.py", dest=folder)),
            "integ": Path(Builder2.build_FMU(SOURCES / "integrator2.py", dest=folder)),
            "lag": build_c_fmu(folder),
            "types": build_c_fmu(folder, "types_c", "Types", "x86_64-linux")}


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


# tests/fmu_sources/types_c: after k steps, at time t, from its inputs and parameters
TYPES_GIVEN = {"x": [4.0, 5.0, 6.0], "gain": 3.0, "f32_in": [1.5, -2.0], "i8_in": -100, "u8_in": 250, "i16_in": 1000,
               "u16_in": 65000, "i32_in": 7, "u32_in": 4294967000, "i64_in": -6000000000,
               "u64_in": 9000000000000000000, "flag_in": True, "label": "xyz", "blob_in": "c0ffee", "mode": 3}
TYPES_OUT = ["y", "f32_out", "i8_out", "u8_out", "i16_out", "u16_out", "i32_out", "u32_out", "i64_out", "u64_out",
             "flag_out", "text", "blob_out", "mode_out", "m", "ramp"]
TYPES_H, TYPES_STOP = 0.01, 0.3


def types_expected(k: int, t: float) -> dict:
    """What the Types FMU's outputs are after k steps, at time t, given TYPES_GIVEN (wrapping as C does)."""
    g = TYPES_GIVEN
    f32 = np.float32
    return {"y[1]": 3.0 * 4.0 + t, "y[2]": 3.0 * 5.0 + t, "y[3]": 3.0 * 6.0 + t,
            "f32_out[1]": float(f32(2.0) * f32(1.5) + f32(t)), "f32_out[2]": float(f32(2.0) * f32(-2.0) + f32(t)),
            "i8_out": (g["i8_in"] - k + 128) % 256 - 128, "u8_out": (g["u8_in"] + k) % 256,
            "i16_out": 2 * g["i16_in"] + k, "u16_out": (g["u16_in"] + 7 * k) % 2**16,
            "i32_out": g["i32_in"] - 1000 * k, "u32_out": (g["u32_in"] + 100000 * k) % 2**32,
            "i64_out": g["i64_in"] * (k + 1), "u64_out": g["u64_in"] - k, "flag_out": g["flag_in"] != bool(k % 2),
            "text": f"xyz#{k}", "blob_out": "eeffc0" + f"{k % 256:02x}", "mode_out": (g["mode"] - 1 + k) % 3 + 1,
            **{f"m[{i},{j}]": 10 * i + j + t for i in (1, 2) for j in (1, 2, 3)},
            **{f"ramp[{q + 1}]": q * t for q in range(4)}}


def _toml(value) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, str):
        return f'"{value}"'
    if isinstance(value, list):
        return "[" + ", ".join(_toml(x) for x in value) + "]"
    return repr(value)


def types_system(third_party, given=TYPES_GIVEN) -> str:
    parameters = ", ".join(f"{k} = {_toml(v)}" for k, v in given.items())
    return f"""
stop_time = {TYPES_STOP}
output_interval = {TYPES_H}
[units.t]
fmu = "{third_party['types']}"
step = {TYPES_H}
parameters = {{ {parameters} }}
[record]
signals = [{", ".join(f'"t.{n}"' for n in TYPES_OUT)}]
"""


def test_every_fmi3_type_is_read_with_its_shape(third_party):
    v = {x.name: x for x in read_variables(third_party["types"])}
    assert (v["x"].type, v["x"].shape) == ("Real", (3,)) and v["m"].shape == (2, 3)
    assert v["ramp"].shape == (4,)  # sized by the structural parameter n
    assert {v[n].native for n in ("f32_in", "i8_in", "u64_in", "blob_in", "mode")} == {
        "Float32", "Int8", "UInt64", "Binary", "Enumeration"}
    assert v["mode"].type == "Integer" and v["blob_in"].type == "Binary" and v["label"].type == "String"


def test_every_fmi3_type_runs_records_one_column_per_entry_and_equals_its_formula(third_party, tmp_path):
    path = tmp_path / "types.toml"
    path.write_text(types_system(third_party))
    out = tmp_path / "types-run"
    assert main(["run", str(path), "--out", str(out)]) == 0
    with open(out / "signals.csv", newline="") as f:
        rows = list(csv.reader(f))
    header = rows[0]
    expected_columns = [c for c in types_expected(0, 0.0)]
    assert header == ["time"] + [f"t.{c}" for c in expected_columns]  # arrays one column per entry, row-major
    assert len(rows) == round(TYPES_STOP / TYPES_H) + 2
    for k, row in enumerate(rows[1:]):
        t = float(row[0])
        assert t == pytest.approx(k * TYPES_H, abs=1e-12)
        want = types_expected(k, t)
        for name, cell in zip(header[1:], row[1:]):
            value = want[name[2:]]
            if isinstance(value, bool):
                assert cell == str(value), (name, k)
            elif isinstance(value, str):
                assert cell == value, (name, k)  # text, and a Binary as hex digits: not b'...'
            elif isinstance(value, int):
                assert int(cell) == value, (name, k)  # exact, the 64-bit ones too
            else:
                assert float(cell) == pytest.approx(value, rel=0, abs=1e-12), (name, k)


def test_every_fmi3_numeric_type_equals_simulate_fmu(third_party, tmp_path):
    path = tmp_path / "types.toml"
    path.write_text(types_system(third_party))
    out = tmp_path / "types-run"
    assert main(["run", str(path), "--out", str(out)]) == 0
    header, ours = read_signals_text(out)
    given = {k: v for k, v in TYPES_GIVEN.items() if k != "blob_in"}  # fmpy sets no Binary start value
    numeric = [n for n in TYPES_OUT if n not in ("text", "blob_out")]
    ref = simulate_and_unload(third_party["types"], stop_time=TYPES_STOP, step_size=TYPES_H, output_interval=TYPES_H,
                              start_values=given, output=numeric)
    assert len(ref) == len(ours)
    for name in numeric:
        columns = [i for i, h in enumerate(header) if h == f"t.{name}" or h.startswith(f"t.{name}[")]
        theirs = np.asarray(ref[name]).reshape(len(ref), -1)
        mine = np.array([[int(r[i]) if ref[name].dtype.kind in "iu" else float(r[i] == "True") if r[i] in (
            "True", "False") else float(r[i]) for i in columns] for r in ours])
        if ref[name].dtype.kind in "iu":
            assert [[int(x) for x in row] for row in theirs] == mine.astype(object).tolist(), name
        else:
            np.testing.assert_allclose(mine, theirs.astype(float), rtol=0, atol=1e-12, err_msg=name)


def read_signals_text(folder):
    with open(Path(folder) / "signals.csv", newline="") as f:
        rows = list(csv.reader(f))
    return rows[0], rows[1:]


def test_array_parameters_must_have_their_shape_and_type(third_party, tmp_path, capsys):
    for given, expected in (({**TYPES_GIVEN, "x": [1.0, 2.0]}, "parameter x is an array of shape [3]"),
                            ({**TYPES_GIVEN, "x": 4.0}, "parameter x is an array of shape [3]"),
                            ({**TYPES_GIVEN, "x": [1.0, "a", 3.0]}, "parameter x entries are Real, got 'a'"),
                            ({**TYPES_GIVEN, "u8_in": 256}, "parameter u8_in is UInt8, got 256"),
                            ({**TYPES_GIVEN, "i8_in": -129}, "parameter i8_in is Int8, got -129"),
                            ({**TYPES_GIVEN, "blob_in": "xyz"}, "parameter blob_in is Binary, got 'xyz'"),
                            ({**TYPES_GIVEN, "n": 6}, "n is a structural parameter")):
        path = tmp_path / "types.toml"
        path.write_text(types_system(third_party, given))
        assert main(["run", str(path), "--check-only"]) == 2
        err = capsys.readouterr().err
        assert expected in err, (given, err)
