"""Our FMUs in another master (libcosim, through an OSP system structure we write), and SSP archives.

    coarse (provider of `region`) <-> fine0 (consumer), one rate h = 1 ms, the tool pressing with a
    fixed force (the tiny body)

libcosim's fixed-step algorithm steps every unit on the values of the last communication point
(Jacobi); our master does the same with algorithm = "jacobi", and then both give the same port forces.
Our default order (a port's consumer steps first, the provider corrects with its new force) gives
different ones: that is the scheme the Norton port needs.
"""

import csv
import zipfile
from pathlib import Path

import numpy as np
import pytest

from orchestrator.cli import main
from orchestrator.errors import ScenarioError
from orchestrator.exchange import read_ssp, write_osp, write_ssp
from orchestrator.run import run_system
from tests.test_run import PARENT_CHILD, system_text

H, STEPS = 1e-3, 40
PRESS = (0.0, 0.0, -0.02)  # N on the body at the tool


def one_rate_text(fmus, algorithm="fast-first"):
    tool = f'"tool.position" = [0.01, 0.01, 0.02], "tool.f" = [{", ".join(map(str, PRESS))}]'
    coarse_in = tool
    return f"""
stop_time = {STEPS * H}
output_interval = {H}
algorithm = "{algorithm}"
[units.coarse]
fmu = "{fmus['CoarseMesh']}"
step = {H}
parameters = {{ {coarse_in} }}
[units.fine0]
fmu = "{fmus['FineMesh']}"
step = {H}
parameters = {{ region_index = 0, {tool} }}
{PARENT_CHILD}[record]
signals = ["fine0.region.f", "coarse.port_force_total"]
"""


def ours(tmp_path, fmus, algorithm):
    path = tmp_path / f"{algorithm}.toml"
    path.write_text(one_rate_text(fmus, algorithm))
    out = run_system(path, out=tmp_path / f"run_{algorithm}", progress=False)
    with open(out / "signals.csv") as f:
        rows = list(csv.reader(f))
    return path, rows[0], np.array(rows[1:], dtype=float)


LIBCOSIM_RUN = """
import json, sys
from libcosimpy.CosimExecution import CosimExecution
from libcosimpy.CosimLogging import CosimLogLevel, log_output_level
from libcosimpy.CosimObserver import CosimObserver
from orchestrator.fmi import hold_pythonfmu_library
structure, slave, refs, steps, fmu = sys.argv[1], sys.argv[2], json.loads(sys.argv[3]), int(sys.argv[4]), sys.argv[5]
hold_pythonfmu_library(fmu)  # before libcosim loads our FMUs (docs/design.md, "Processes at exit")
log_output_level(CosimLogLevel.ERROR)
execution = CosimExecution.from_osp_config_file(structure)
observer = CosimObserver.create_last_value()
execution.add_observer(observer)
index = {s.name.decode(): s.index for s in execution.slave_infos()}[slave]
rows = []
for _ in range(steps):
    if not execution.step():
        sys.exit("libcosim: a step failed")
    rows.append(observer.last_real_values(index, refs))
del execution, observer
with open("/proc/self/maps") as maps:  # the FMUs' libraries that libcosim left loaded
    left = sorted({line.split()[5] for line in maps if "libcosim_" in line and ".so" in line})
print(json.dumps({"rows": rows, "left": left}))
"""


def test_libcosim_runs_our_fmus_from_our_osp_structure_with_the_same_port_forces(tiny2, tmp_path):
    import json
    import subprocess
    import sys

    from orchestrator.fmi import read_variables

    path, header, jacobi = ours(tmp_path, tiny2, "jacobi")
    structure = write_osp(path, tmp_path / "osp")
    refs = {v.name: v.value_reference for v in read_variables(tiny2["FineMesh"])}
    names = [h[len("fine0."):] for h in header if h.startswith("fine0.region.f[")]
    # in a process of its own: libcosim loads and unloads the pythonfmu FMUs itself, and what they left
    # in this interpreter crashed a later garbage collection. Without the held copy of pythonfmu's
    # library the first FMU library libcosim loaded stayed loaded after the execution was freed, to be
    # torn down at exit, where pythonfmu writes to freed memory (valgrind; this test's process aborted
    # at exit once in CI before the cause was known, and the test then tried such a run again)
    done = subprocess.run([sys.executable, "-c", LIBCOSIM_RUN, str(structure.parent), "fine0",
                           json.dumps([refs[n] for n in names]), str(STEPS), str(tiny2["FineMesh"])],
                          capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr[-2000:]
    result = json.loads(done.stdout.splitlines()[-1])
    assert result["left"] == [], result["left"]
    theirs = np.array(result["rows"])
    mine = jacobi[1:, [header.index(f"fine0.{n}") for n in names]]
    scale = np.abs(mine).max()
    assert scale > 1e-4  # N: the press reached the parent
    assert np.abs(theirs - mine).max() <= 1e-9 * scale
    # our own order is another scheme: at one rate the provider corrects with the consumer's new force
    _, _, fast_first = ours(tmp_path, tiny2, "fast-first")
    lag = np.abs(fast_first[1:, [header.index(f"fine0.{n}") for n in names]] - mine).max()
    assert lag > 1e-3 * scale


def test_osp_structure_lists_every_link_and_start_value(tiny2, tmp_path):
    from xml.etree import ElementTree as ET

    from orchestrator.opening import check_system

    path = tmp_path / "system.toml"
    path.write_text(one_rate_text(tiny2, "jacobi"))
    root = ET.parse(write_osp(path, tmp_path / "osp")).getroot()
    ns = {"o": "http://opensimulationplatform.com/MSMI/OSPSystemStructure"}
    _, system = check_system(path)
    assert len(root.findall("o:Connections/o:VariableConnection", ns)) == len(system.links)
    fine = root.find("o:Simulators/o:Simulator[@name='fine0']", ns)
    values = {v.get("variable"): v[0].get("value") for v in fine.find("o:InitialValues", ns)}
    assert values["region_index"] == "0" and float(values["tool.f[3]"]) == PRESS[2] and float(values["step"]) == H


def test_ssp_round_trip_runs_to_the_same_results(tiny2, tmp_path):
    path, header, before = ours(tmp_path, tiny2, "fast-first")
    archive = write_ssp(path, tmp_path / "system.ssp")
    with zipfile.ZipFile(archive) as z:
        assert "SystemStructure.ssd" in z.namelist()
        # in step order: the port's consumer (fine0) steps before its provider at equal rates
        assert sorted(n for n in z.namelist() if n.endswith(".fmu")) == ["resources/00_FineMesh.fmu",
                                                                         "resources/01_CoarseMesh.fmu"]
    from fmpy.ssp.ssd import read_ssd

    ssd = read_ssd(str(archive), validate=True)  # fmpy checks it against the SSP 1.0 schema
    assert [c.name for c in ssd.system.elements] == ["fine0", "coarse"]
    back = read_ssp(archive, tmp_path / "imported")
    # SSP carries no recording: ask for the same signals at the same interval, then compare
    back.write_text(f"output_interval = {H}\n" + back.read_text()
                    + '\n[record]\nsignals = ["fine0.region.f", "coarse.port_force_total"]\n')
    out = run_system(back, out=tmp_path / "run_back", progress=False)
    with open(out / "signals.csv") as f:
        rows = list(csv.reader(f))
    assert rows[0] == header
    np.testing.assert_allclose(np.array(rows[1:], dtype=float), before, rtol=0, atol=1e-12)


def test_exporting_conditional_units_or_importing_junk_is_refused(tiny, tmp_path, capsys):
    path = tmp_path / "system.toml"
    path.write_text(system_text(tiny, 0.01, 0.05))  # fine0 has active_when
    assert main(["export", str(path), "--osp", str(tmp_path / "osp")]) == 2
    err = capsys.readouterr().err
    assert "fine0" in err and "have active_when; OSP and SSP have no conditional activation" in err
    junk = tmp_path / "junk.ssp"
    junk.write_text("no zip")
    with pytest.raises(ScenarioError, match="not an SSP archive"):
        read_ssp(junk, tmp_path / "x")
    slip = tmp_path / "slip.ssp"
    with zipfile.ZipFile(slip, "w") as z:
        z.writestr("../evil.txt", "x")
        z.writestr("SystemStructure.ssd", "<x/>")
    with pytest.raises(ScenarioError, match="unsafe path"):
        read_ssp(slip, tmp_path / "y")


def test_exporting_fmi3_array_ports_is_refused_with_what_to_do(tiny, tmp_path, capsys):
    # both formats as written connect scalars: an FMI 3 build's array ports are refused, and the message
    # says to export the FMI 2 build
    path = tmp_path / "system.toml"
    path.write_text(one_rate_text(tiny, "jacobi"))
    for option, out in (("--osp", tmp_path / "osp"), ("--ssp", tmp_path / "s.ssp")):
        assert main(["export", str(path), option, str(out)]) == 2
        err = capsys.readouterr().err
        assert "is an FMI 3 array" in err and "norton-cosim build --fmi 2" in err, err
        assert not out.exists()
