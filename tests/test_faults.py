"""Faults during a run lose nothing and explain themselves: a unit raising, a NaN, a diverging parameter,
SIGINT. What was recorded up to the fault is on disk and readable (CSV, VTU series, npz).

    the tiny body's system (tests/test_run.py) + a fault-injection unit (tests/fmu_sources/faulty2.py)
"""

import csv
import json
import os
import re
import signal
import subprocess
import sys
import time
import zipfile
from pathlib import Path
from xml.etree import ElementTree as ET

import meshio
import numpy as np
import pytest

from orchestrator.cli import main
from orchestrator.errors import ScenarioError, SimulationError
from orchestrator.run import run_system
from tests.test_run import system_text

SOURCES = Path(__file__).parent / "fmu_sources"
ROOT = Path(__file__).parents[1]


@pytest.fixture(scope="module")
def faulty(tmp_path_factory):
    from pythonfmu.builder import FmuBuilder

    return Path(FmuBuilder.build_FMU(SOURCES / "faulty2.py", dest=tmp_path_factory.mktemp("faulty")))


def with_faulty(tiny, faulty, stop=0.2, fail_at=-1.0, nan_at=-1.0, second=False):
    text = system_text(tiny, 0.01, stop).replace('signals = ["device.tool.f", "device.tool.position"]',
                                                 'signals = ["device.tool.f", "faulty.y"]')
    text += f"""
[units.faulty]
fmu = "{faulty}"
step = 0.01
parameters = {{ fail_at = {fail_at}, nan_at = {nan_at}, u = 0.0 }}
"""
    if second:  # values move only along connections: the NaN check sits there
        text += f"""
[units.after]
fmu = "{faulty}"
step = 0.01
[[connections]]
signal = ["faulty.y", "after.u"]
"""
    return text


def read_csv(path):
    with open(path) as f:
        rows = list(csv.reader(f))
    return rows[0], np.array([[float(x) if x else np.nan for x in r] for r in rows[1:]])


def readable_fields(folder):
    """Frames of coarse.field.u as read back from the VTU series the .pvd lists, and the npz."""
    pvd = ET.parse(folder / "fields" / "coarse.field.u.pvd").getroot()
    files = [folder / "fields" / d.get("file") for d in pvd.iter("DataSet")]
    frames = [meshio.read(f).point_data["displacement"] for f in files]
    npz = np.load(folder / "fields" / "coarse.field.u.npz")
    return [float(d.get("timestep")) for d in pvd.iter("DataSet")], frames, npz


def test_unit_raising_mid_run_keeps_signals_and_fields(tiny, faulty, tmp_path):
    path = tmp_path / "system.toml"
    path.write_text(with_faulty(tiny, faulty, fail_at=0.055))
    # In a process of its own, as the CLI runs. pythonfmu answers the unit's exception with fmi2Fatal,
    # after which the unit is left alone (orchestrator.fmi.FATAL): freeing it crashed such a process in
    # its teardown in about 2 runs of 10, and this test then tried a crashed run again.
    out = tmp_path / "out"
    done = subprocess.run([sys.executable, "-m", "orchestrator.cli", "run", str(path), "--out", str(out)],
                          capture_output=True, text=True, timeout=300, cwd=ROOT, env=dict(os.environ, PYTHONPATH=str(ROOT)))
    # the FMU says what it says (pythonfmu: "Fatal py exception encountered"); we add unit and time
    assert done.returncode == 2 and "Traceback" not in done.stderr
    assert re.search(r"error: unit faulty: step at t = 0.05 s failed: \S", done.stderr), done.stderr[-1000:]
    # the unit's own words reach the user: pythonfmu puts them on a second line, which was dropped
    assert "RuntimeError('injected failure at t = 0.06')" in done.stderr, done.stderr[-1000:]
    header, data = read_csv(out / "signals.csv")
    assert header[:2] == ["time", "device.tool.f[1]"] and data[-1, 0] == pytest.approx(0.05)
    np.testing.assert_allclose(data[:, header.index("faulty.y")], data[:, 0])  # y = t: every row complete
    times, frames, npz = readable_fields(out)
    assert times == pytest.approx(list(data[:, 0])) and len(frames) == len(data)
    assert npz["values"].shape[0] == len(data) and np.isfinite(npz["values"]).all()
    error = (out / "error.txt").read_text()
    assert "unit faulty: step at t = 0.05 s failed" in error
    assert "what unit faulty logged last:" in error and "injected failure" in error  # its messages in full


def test_nan_output_stops_the_run_naming_unit_variable_and_time(tiny, faulty, tmp_path):
    path = tmp_path / "system.toml"
    path.write_text(with_faulty(tiny, faulty, nan_at=0.03, second=True))
    with pytest.raises(SimulationError, match=r"unit faulty: output y is nan at t = 0.03 s"):
        run_system(path, out=tmp_path / "out", progress=False)
    header, data = read_csv(tmp_path / "out" / "signals.csv")
    assert data[-1, 0] == pytest.approx(0.02) and np.isfinite(data).all()


def test_diverging_parameter_choice_is_caught(tiny, tmp_path):
    # the operator's PD stiffness enters the device explicitly: h^2 kp / m = 1250 per step diverges
    text = system_text(tiny, 0.01, 0.2).replace('"operator.depth"', '"operator.kp" = 1e9, "operator.depth"')
    path = tmp_path / "system.toml"
    path.write_text(text)
    with pytest.raises(SimulationError, match=r"unit device: output tool\.\S+ is (nan|inf|-inf) at t = "):
        run_system(path, out=tmp_path / "out", progress=False)
    header, data = read_csv(tmp_path / "out" / "signals.csv")
    assert len(data) >= 1 and data[0, 0] == 0.0


def test_sigint_stops_cleanly_and_keeps_everything(tiny, faulty, tmp_path):
    path = tmp_path / "system.toml"
    path.write_text(with_faulty(tiny, faulty, stop=600.0))
    out = tmp_path / "out"
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    proc = subprocess.Popen([sys.executable, "-m", "orchestrator.cli", "run", str(path), "--out", str(out)],
                            stderr=subprocess.PIPE, stdout=subprocess.PIPE, text=True, env=env, cwd=ROOT)
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline:  # wait until frames are being written
        frames = list((out / "fields" / "coarse.field.u").glob("*.vtu")) if (out / "fields").exists() else []
        if len(frames) >= 5:
            break
        time.sleep(0.2)
    proc.send_signal(signal.SIGINT)
    stdout, stderr = proc.communicate(timeout=120)
    assert proc.returncode == 130, stderr
    assert "Traceback" not in stderr and "stopped: interrupted at t = " in stderr
    header, data = read_csv(out / "signals.csv")
    assert 0 < data[-1, 0] < 600 and np.isfinite(data[:, header.index("faulty.y")]).all()
    times, frames, npz = readable_fields(out)
    assert len(frames) >= 5 and npz["values"].shape[0] >= len(frames)
    assert json.loads((out / "timing.json").read_text())["simulated_seconds"] == pytest.approx(data[-1, 0], abs=0.011)


def test_a_run_never_writes_into_a_used_folder(tiny, tmp_path):
    path = tmp_path / "system.toml"
    path.write_text(system_text(tiny, 0.01, 0.02))
    out = tmp_path / "out"
    out.mkdir()
    (out / "earlier.csv").write_text("precious")
    with pytest.raises(ScenarioError, match="exists and is not empty; a run never overwrites another"):
        run_system(path, out=out, progress=False)
    assert (out / "earlier.csv").read_text() == "precious" and len(list(out.iterdir())) == 1


def test_fmus_older_than_their_sources_are_reported(tiny, tmp_path, capsys):
    stale = tmp_path / "HapticDevice.fmu"
    with zipfile.ZipFile(tiny["HapticDevice"]) as src, zipfile.ZipFile(stale, "w") as dst:
        for name in src.namelist():
            data = src.read(name)
            if name == "resources/build_info.json":
                info = json.loads(data)
                info["sources"]["models/units/device.py"] = "0" * 64  # as if device.py changed since the build
                data = json.dumps(info)
            dst.writestr(name, data)
    fresh = tmp_path / "fresh.toml"
    fresh.write_text(system_text(tiny, 0.01, 0.02))
    assert main(["run", str(fresh), "--check-only"]) == 0
    assert "warning" not in capsys.readouterr().err  # the FMUs the tests built are current
    path = tmp_path / "system.toml"
    path.write_text(system_text(tiny, 0.01, 0.02).replace(str(tiny["HapticDevice"]), str(stale)))
    assert main(["run", str(path), "--check-only"]) == 0
    err = capsys.readouterr().err
    assert "warning: HapticDevice.fmu (units device) is older than its sources: models/units/device.py" in err
