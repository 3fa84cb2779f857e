"""The package as a user gets it: the wheel, installed with its declared dependencies into a fresh virtual
environment outside the tree, builds the FMUs (FMI 3, the default) and runs a shipped system.

Nothing of the work tree is on that environment's path, so a dependency the default path needs but the
package does not declare (pythonfmu3 once was only a test extra) fails here.
"""

import csv
import os
import shutil
import subprocess
import sys
import venv
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def _run(args, cwd, timeout=900):
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "VIRTUAL_ENV", "PYTHONHOME")}
    env["OPENBLAS_NUM_THREADS"] = "1"
    done = subprocess.run(args, cwd=cwd, env=env, capture_output=True, text=True, timeout=timeout)
    assert done.returncode == 0, f"{' '.join(map(str, args))} exited {done.returncode}:\n{done.stdout}\n{done.stderr}"
    return done.stdout + done.stderr


def _copy_tracked(into: Path):
    listed = subprocess.run(["git", "ls-files", "-z", "--cached", "--others", "--exclude-standard"], cwd=ROOT,
                            capture_output=True, check=True).stdout
    for name in filter(None, listed.decode().split("\0")):
        if (ROOT / name).is_file():  # a file deleted but not yet committed is listed too
            (into / name).parent.mkdir(parents=True, exist_ok=True)
            shutil.copy2(ROOT / name, into / name)


@pytest.mark.slow
def test_wheel_installs_builds_and_runs(tmp_path):
    source = tmp_path / "source"  # the files git has or would add, as a clone has them (and the build's
    _copy_tracked(source)          # build/ folder lands there, not in the work tree)
    wheels = tmp_path / "wheels"
    _run([sys.executable, "-m", "pip", "wheel", "--quiet", "--no-deps", "-w", wheels, source], cwd=tmp_path)
    (wheel,) = wheels.glob("norton_cosim-*.whl")

    env = tmp_path / "env"
    venv.create(env, with_pip=True)
    python = env / "bin" / "python"
    _run([python, "-m", "pip", "install", "--quiet", "--disable-pip-version-check", wheel], cwd=tmp_path)

    work = tmp_path / "user"  # a folder of the user's, away from the tree
    work.mkdir()
    where = _run([python, "-c", "import models, orchestrator, fmus; print(models.__file__)"], cwd=work)
    assert str(ROOT) not in where and str(env) in where, where

    _run([env / "bin" / "norton-cosim", "build", "--no-validate"], cwd=work)
    site = Path(where.strip().splitlines()[-1]).parents[1]
    assert sorted(p.name for p in (site / "fmus" / "build").glob("*.fmu")) == [
        "CoarseMesh.fmu", "Cutting.fmu", "FineMesh.fmu", "HapticDevice.fmu"]

    out = work / "run"
    _run([env / "bin" / "norton-cosim", "run", site / "models" / "systems" / "palpation.toml",
          "--stop-time", "0.8", "--out", out], cwd=work)
    with open(out / "signals.csv") as f:
        rows = list(csv.DictReader(f))
    assert float(rows[-1]["time"]) == pytest.approx(0.8)
    assert rows[-1]["device.contact"] == "True" and float(rows[-1]["device.rendered_force[3]"]) > 0.01  # N: pressing


LOADED_THEN_BUILT = """
import sys
from orchestrator.fmi import FmuSlave
from fmus.build import build_fmu, load_config

slave = FmuSlave(sys.argv[1], "device")  # the FMU's resources folder is now on this process's path
try:
    build_fmu("HapticDevice", load_config(None), sys.argv[2])
except RuntimeError as exc:
    print(exc)
    sys.exit(3)
"""


def test_a_build_after_an_fmu_loaded_refuses_the_fmus_copy_of_pythonfmu(tiny, tmp_path):
    # the FMU's pythonfmu3 (Python files only) comes first on the path once it is loaded: building with
    # it gave FMUs without a binary ("no binary for x86_64-linux (has: none)") and no word of why
    done = subprocess.run([sys.executable, "-c", LOADED_THEN_BUILT, str(tiny["HapticDevice"]), str(tmp_path / "out")],
                          cwd=ROOT, capture_output=True, text=True, timeout=300)
    assert done.returncode == 3, done.stdout + done.stderr
    assert "has no binaries" in done.stdout and "build in a process that has loaded no FMU" in done.stdout
    assert not list((tmp_path / "out").glob("*.fmu"))
