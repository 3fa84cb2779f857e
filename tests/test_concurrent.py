"""execution = "concurrent": each unit in a worker process of its own (orchestrator/workers.py).

Deterministic (no real-time pacing), the concurrent run is the sequential master's run: the same
signals and fields, region switches and a cut included. A worker that dies stops the run with one
message and what was recorded on disk; no worker outlives the master, whether it is stopped by Ctrl-C
or killed.
"""

import json
import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from orchestrator.cli import main
from orchestrator.errors import ScenarioError
from orchestrator.recorders import read_signals
from orchestrator.run import run_system
from tests.test_run import system_text

ROOT = Path(__file__).resolve().parents[1]
SOURCES = Path(__file__).parent / "fmu_sources"


def _system(fmus, name, folder: Path, **replace) -> Path:
    text = (ROOT / "models" / "systems" / f"{name}.toml").read_text()
    for unit, path in fmus.items():
        text = text.replace(f'"../../fmus/build/{unit}.fmu"', f'"{path}"')
    for old, new in replace.items():
        text = text.replace(old, new)
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / f"{name}.toml"
    path.write_text(text)
    return path


@pytest.mark.parametrize("name", ["palpation", "cutting"])
def test_a_concurrent_run_is_the_sequential_run(paper, tmp_path, name):
    path = _system(paper, name, tmp_path, **{"stop_time = 3.0": "stop_time = 2.5"})
    runs = {mode: run_system(path, out=tmp_path / mode, progress=False, execution=mode)
            for mode in ("sequential", "concurrent")}
    (h1, a), (h2, b) = (read_signals(runs[m] / "signals.csv") for m in ("sequential", "concurrent"))
    assert h1 == h2 and a.shape == b.shape and a.shape[0] == 501
    assert set(a[:, h1.index("coarse.active_region")]) >= {0.0, 1.0}  # a region switch happened
    np.testing.assert_allclose(b, a, rtol=0, atol=1e-12)
    for field in ("coarse.field.u", "fine0.field.u", "fine1.field.u"):
        x, y = (np.load(runs[m] / "fields" / f"{field}.npz")["values"] for m in ("sequential", "concurrent"))
        np.testing.assert_allclose(y, x, rtol=0, atol=1e-12, equal_nan=True)
    timing = {m: json.loads((runs[m] / "timing.json").read_text()) for m in runs}
    assert timing["concurrent"]["execution"] == "concurrent"
    assert 'execution = "concurrent"' in (runs["concurrent"] / "run.toml").read_text()
    # each worker's own CPU time (its FMU's set-up and steps): there in concurrent runs, not in sequential
    units = timing["concurrent"]["units"]
    assert all(units[u]["worker_cpu_seconds"] > 0 for u in units) and units["coarse"]["steps"] == 250
    assert not any("worker_cpu_seconds" in v for v in timing["sequential"]["units"].values())


@pytest.fixture(scope="module")
def crasher(tmp_path_factory):
    from pythonfmu3.builder import FmuBuilder

    return Path(FmuBuilder.build_FMU(SOURCES / "crasher3.py", dest=tmp_path_factory.mktemp("crasher")))


def _with_crasher(tiny, crasher, stop, exit_at, execution="concurrent"):
    text = system_text(tiny, 0.01, stop).replace('signals = ["device.tool.f", "device.tool.position"]',
                                                 'signals = ["device.tool.f", "crash.y"]')
    return f'execution = "{execution}"\n' + text + f"""
[units.crash]
fmu = "{crasher}"
step = 0.01
parameters = {{ exit_at = {exit_at} }}
"""


def _children(pid: int) -> set:
    """Every descendant process of ``pid`` (from /proc)."""
    parents = {}
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit():
            try:
                fields = (entry / "stat").read_text().rsplit(")", 1)[1].split()
                parents.setdefault(int(fields[1]), []).append(int(entry.name))
            except (OSError, IndexError, ValueError):
                continue
    out, todo = set(), [pid]
    while todo:
        for child in parents.get(todo.pop(), []):
            if child not in out:
                out.add(child)
                todo.append(child)
    return out


def _alive(pids) -> set:
    alive = set()
    for p in pids:
        try:
            state = (Path("/proc") / str(p) / "stat").read_text().rsplit(")", 1)[1].split()[0]
        except OSError:
            continue
        if state != "Z":
            alive.add(p)
    return alive


def test_a_worker_that_dies_stops_the_run_with_one_message_and_keeps_the_results(tiny, crasher, tmp_path):
    # the master in a process of its own, as a user's run is: inside a test process that had run hundreds
    # of tests before (pytest-xdist), this run took that process down with it, reproducibly, and only there
    # (not alone, nor beside tests/test_live.py): not understood yet, and not seen in a fresh process
    path = tmp_path / "system.toml"
    path.write_text(_with_crasher(tiny, crasher, 0.3, 0.105))
    done = subprocess.run([sys.executable, "-m", "orchestrator.cli", "run", str(path), "--out", str(tmp_path / "out")],
                          capture_output=True, text=True, cwd=ROOT, env=dict(os.environ, PYTHONPATH=str(ROOT)),
                          timeout=300)
    assert done.returncode == 2, done.stdout + done.stderr
    said = [line for line in done.stderr.splitlines() if line.startswith("error:")]
    assert len(said) == 1 and re.search(r"unit crash: its worker process \(pid \d+\) died \(exit code 7\)", said[0]), \
        done.stderr
    header, data = read_signals(tmp_path / "out" / "signals.csv")
    assert data[-1, 0] == pytest.approx(0.1) and np.isfinite(data[:, header.index("crash.y")]).all()
    assert "died (exit code 7)" in (tmp_path / "out" / "error.txt").read_text()
    assert (tmp_path / "out" / "timing.json").is_file()


@pytest.mark.parametrize("how", ["sigint", "sigkill"])
def test_no_worker_outlives_the_master(tiny, crasher, tmp_path, how):
    path = tmp_path / "system.toml"
    path.write_text(_with_crasher(tiny, crasher, 600.0, -1.0))
    out = tmp_path / "out"
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    proc = subprocess.Popen([sys.executable, "-m", "orchestrator.cli", "run", str(path), "--out", str(out)],
                            stderr=subprocess.PIPE, stdout=subprocess.PIPE, text=True, env=env, cwd=ROOT,
                            start_new_session=True)
    deadline, workers = time.monotonic() + 120, set()
    while time.monotonic() < deadline:  # running: the workers are up and rows are being written
        workers = _children(proc.pid)
        if len(workers) >= 5 and (out / "signals.csv").is_file() and len(
                (out / "signals.csv").read_text().splitlines()) > 20:
            break
        time.sleep(0.2)
    assert len(workers) >= 5, "the workers did not start"  # coarse, fine0, fine1, device, crash
    if stop_and_reap(proc, workers, how):
        _, data = read_signals(out / "signals.csv")
        assert 0 < data[-1, 0] < 600


def stop_and_reap(proc, workers: set, how: str) -> str | None:
    """Stop the run ``proc`` by Ctrl-C to its process group ("sigint": it must end as an interrupted run
    does; returns its stderr) or by SIGKILL of the master ("sigkill": None); then none of ``workers``
    may be left."""
    stderr = None
    if how == "sigint":
        os.killpg(proc.pid, signal.SIGINT)  # Ctrl-C in a terminal reaches the whole process group
        _, stderr = proc.communicate(timeout=120)
        assert proc.returncode == 130, stderr
        assert "stopped: interrupted at t = " in stderr and "Traceback" not in stderr
    else:
        proc.kill()
        proc.communicate(timeout=60)
    deadline = time.monotonic() + 30
    while _alive(workers) and time.monotonic() < deadline:
        time.sleep(0.1)
    assert not _alive(workers), f"workers left after {how}: {sorted(_alive(workers))}"
    return stderr


def test_execution_must_be_one_of_the_three(tiny, tmp_path, capsys):
    path = tmp_path / "system.toml"
    path.write_text('execution = "parallel"\n' + system_text(tiny, 0.01, 0.05))
    assert main(["run", str(path), "--check-only"]) == 2
    assert "execution must be one of sequential, concurrent, haptic-loop, got 'parallel'" in capsys.readouterr().err
    with pytest.raises(ScenarioError):
        run_system(path, out=tmp_path / "out", progress=False)
