"""The FMUs: validation, port conformance, broken FMUs, save/restore, running alone, error messages.

A tiny body (2 x 2 x 1 Hex20 parent, one-brick regions) keeps the ports narrow, so fmpy's validation
(which parses every variable name) stays quick; the paper-size FMUs are validated once at the end.
"""

import os
import re
import subprocess
import sys
import zipfile
from pathlib import Path
from xml.etree import ElementTree as ET

import numpy as np
import pytest
from fmpy.validation import validate_fmu

from orchestrator.conformance import check_fmu
from orchestrator.errors import SimulationError
from orchestrator.fmi import FmuSlave
from tests.fmu_tools import simulate_and_unload

TINY = """
[body]
element = "Hex20"
divisions = [2, 2, 1]
size = [0.04, 0.04, 0.02]
child_element = "Hex20"
subdivision = 2
patch = [1, 1]
region_origins = [[0, 0], [1, 1]]
"""
PORTS = {
    "CoarseMesh": {"region": "provider"},
    "FineMesh": {"region": "consumer", "tool": "provider"},
    "HapticDevice": {"tool": "consumer"},
    "Cutting": {"region": "consumer", "tool": "provider"},
}
STEPS = {"CoarseMesh": 0.01, "FineMesh": 1e-3, "HapticDevice": 2.5e-4, "Cutting": 1e-3}



@pytest.mark.parametrize("name", list(PORTS))
def test_fmu_validates_and_conforms_to_its_ports(tiny, name):
    assert validate_fmu(str(tiny[name])) == []
    assert check_fmu(tiny[name], PORTS[name], validate_model=False) == []
    # the ports found without being told are the same
    assert check_fmu(tiny[name], validate_model=False) == []


def broken_copy(src, dst, edit):
    """Copy an FMU with its model description changed by ``edit(root)``."""
    with zipfile.ZipFile(src) as z:
        entries = {n: z.read(n) for n in z.namelist()}
    root = ET.fromstring(entries["modelDescription.xml"])
    edit(root)
    if root.get("fmiVersion", "").startswith("3"):  # FMI 3: entries name value references; drop them all
        root.find("ModelStructure").clear()
    for unknowns in root.find("ModelStructure"):  # FMI 2: indices shift when a variable goes: drop the lists
        unknowns.clear()
    entries["modelDescription.xml"] = ET.tostring(root, encoding="UTF-8", xml_declaration=True)
    with zipfile.ZipFile(dst, "w") as z:
        for n, data in entries.items():
            z.writestr(n, data)
    return dst


def variable(root, name):
    return next(v for v in root.find("ModelVariables") if v.get("name") == name)


def port_size(path):
    """n of the region port of an FMI 2 build (its region.f_eq0[i] scalars)."""
    with zipfile.ZipFile(path) as z:
        root = ET.fromstring(z.read("modelDescription.xml"))
    return sum(1 for v in root.find("ModelVariables") if v.get("name").startswith("region.f_eq0["))


def test_missing_port_force_is_named(tiny2, tmp_path):
    n = port_size(tiny2["CoarseMesh"])
    bad = broken_copy(tiny2["CoarseMesh"], tmp_path / "bad.fmu",
                      lambda root: root.find("ModelVariables").remove(variable(root, "region.f[3]")))
    problems = check_fmu(bad, PORTS["CoarseMesh"], validate_model=False)
    assert any(p.startswith("region.f[3]: missing") and f"n = {n}" in p for p in problems), problems


def test_wrong_causality_is_named(tiny2, tmp_path):
    bad = broken_copy(tiny2["HapticDevice"], tmp_path / "bad.fmu",
                      lambda root: variable(root, "tool.f[1]").set("causality", "input"))
    problems = check_fmu(bad, PORTS["HapticDevice"], validate_model=False)
    assert "tool.f[1]: causality input, expected output" in problems


def test_size_mismatch_is_named(tiny2, tmp_path):
    n = port_size(tiny2["FineMesh"])
    bad = broken_copy(tiny2["FineMesh"], tmp_path / "bad.fmu",
                      lambda root: root.find("ModelVariables").remove(variable(root, f"region.Z[{n},{n}]")))
    problems = check_fmu(bad, PORTS["FineMesh"], validate_model=False)
    assert f"region.Z[{n},{n}]: missing (the port has n = {n})" in problems


def test_the_port_spring_is_optional_and_checked_when_there(tiny2, tmp_path):
    n = port_size(tiny2["CoarseMesh"])

    def drop(keep):
        def edit(root):
            variables = root.find("ModelVariables")
            for v in [v for v in variables if v.get("name").startswith("region.S[") and not keep(v.get("name"))]:
                variables.remove(v)
        return edit

    without = broken_copy(tiny2["CoarseMesh"], tmp_path / "without.fmu", drop(lambda name: False))
    assert check_fmu(without, PORTS["CoarseMesh"], validate_model=False) == []
    short = broken_copy(tiny2["CoarseMesh"], tmp_path / "short.fmu", drop(lambda name: name != f"region.S[{n},{n}]"))
    assert f"region.S[{n},{n}]: missing (the port has n = {n})" in check_fmu(short, PORTS["CoarseMesh"],
                                                                             validate_model=False)


def test_wrong_type_wrong_role_and_no_port_at_all(tiny2, tmp_path):
    def real_version(root):
        variable(root, "region.version").find("Integer").tag = "Real"

    bad = broken_copy(tiny2["CoarseMesh"], tmp_path / "bad.fmu", real_version)
    assert "region.version: type Real, expected Integer" in check_fmu(bad, PORTS["CoarseMesh"], validate_model=False)
    wrong_role = check_fmu(tiny2["CoarseMesh"], {"region": "consumer"}, validate_model=False)
    n = port_size(tiny2["CoarseMesh"])
    # one line per port quantity and kind of problem, with counts, not one per scalar
    assert f"region.Z: {n * n} of {n * n} entries causality output, expected input (region.Z[1,1] to region.Z[{n},{n}])" \
        in wrong_role
    assert f"region.f: {n} of {n} entries causality input, expected output (region.f[1] to region.f[{n}])" in wrong_role
    assert len(wrong_role) == 9  # n, Z, S, f_eq0, f_eq1, t0, H, version, f
    problems = check_fmu(tiny2["HapticDevice"], {"region": "provider"}, validate_model=False)
    assert problems == ["port region: no region.f_eq0 array or region.f_eq0[i] variables, so no port of that name"]


def test_fmi3_port_problems_are_named_per_array(tiny, tmp_path):
    # FMI 3: each port quantity is one array; a missing one, a wrong shape, a wrong causality, a wrong
    # role are one line each
    def dims(root, name):
        return [int(d.get("start")) for d in variable(root, name).findall("Dimension")]

    with zipfile.ZipFile(tiny["CoarseMesh"]) as z:
        n = dims(ET.fromstring(z.read("modelDescription.xml")), "region.f_eq0")[0]
    missing = broken_copy(tiny["CoarseMesh"], tmp_path / "missing.fmu",
                          lambda root: root.find("ModelVariables").remove(variable(root, "region.f")))
    assert f"region.f: missing (input Float64 [{n}])" in check_fmu(missing, PORTS["CoarseMesh"], validate_model=False)
    # FMI 3's own type names, in what is missing and in what is wrong

    def float_version(root):
        variable(root, "region.version").tag = "Float64"
    floating = broken_copy(tiny["CoarseMesh"], tmp_path / "floating.fmu", float_version)
    assert "region.version: type Float64, expected Int64 (or another integer type)" in check_fmu(
        floating, PORTS["CoarseMesh"], validate_model=False)

    def flat_z(root):
        z = variable(root, "region.Z")
        z.remove(z.findall("Dimension")[1])
    flat = broken_copy(tiny["CoarseMesh"], tmp_path / "flat.fmu", flat_z)
    assert f"region.Z: shape [{n}], expected [{n}, {n}]" in check_fmu(flat, PORTS["CoarseMesh"], validate_model=False)
    wrong = broken_copy(tiny["HapticDevice"], tmp_path / "wrong.fmu",
                        lambda root: variable(root, "tool.f").set("causality", "input"))
    assert "tool.f: causality input, expected output" in check_fmu(wrong, PORTS["HapticDevice"], validate_model=False)
    wrong_role = check_fmu(tiny["CoarseMesh"], {"region": "consumer"}, validate_model=False)
    assert "region.Z: causality output, expected input" in wrong_role and len(wrong_role) == 9  # with region.S


def test_not_an_fmu(tmp_path):
    junk = tmp_path / "junk.fmu"
    junk.write_text("not a zip")
    problems = check_fmu(junk)
    assert problems and all("junk.fmu" in p for p in problems)


@pytest.mark.parametrize("name", list(PORTS))
def test_each_fmu_runs_alone_in_simulate_fmu(tiny, name):
    result = simulate_and_unload(tiny[name], stop_time=0.03)
    assert len(result) > 1
    assert all(np.all(np.isfinite(result[c])) for c in result.dtype.names)


def drive(slave, name, t, steps):
    """Step ``slave`` with a non-trivial input so that save/restore has something to restore."""
    h = STEPS[name]
    out = []
    for k in range(steps):
        if name in ("FineMesh", "Cutting"):
            set_entry(slave, "tool.f", 3, -0.01 * np.sin(40 * (t + h)))
        if name == "CoarseMesh":
            set_entry(slave, "region.f", 3, 0.01 * np.sin(40 * (t + h)))
        slave.do_step(t, h)
        t += h
        names = [n for n, v in slave.variables.items() if v.causality == "output" and v.type in ("Real", "Float64")]
        out.append([x for n in names for x in np.ravel(slave.get([n])[n])])
    return t, np.array(out)


def set_entry(slave, name, k, value):
    """Set entry k (from 1) of vector ``name``: one entry of an FMI 3 array (the others kept), or the
    FMI 2 scalar name[k]."""
    if name in slave.variables:
        values = slave.get([name])[name]
        values[k - 1] = value
        slave.set({name: values})
    else:
        slave.set({f"{name}[{k}]": value})


@pytest.mark.parametrize("build", ["tiny", "tiny2"])
@pytest.mark.parametrize("name", list(PORTS))
def test_save_run_restore_run_gives_identical_outputs(build, name, request):
    slave = FmuSlave(request.getfixturevalue(build)[name], name.lower())
    try:
        slave.setup()
        t, _ = drive(slave, name, 0.0, 3)
        state = slave.save()
        _, first = drive(slave, name, t, 4)
        slave.restore(state)
        _, second = drive(slave, name, t, 4)
    finally:
        slave.terminate()
    assert np.abs(first).max() > 0
    assert np.array_equal(first, second)


def test_python_error_in_a_unit_reaches_the_user_with_its_message(tiny):
    slave = FmuSlave(tiny["FineMesh"], "fine", {"nu": 0.5})
    try:
        with pytest.raises(SimulationError, match=r"unit fine: .*Poisson's ratio nu must lie in \(-1, 0.5\)"):
            slave.setup()
            slave.do_step(0.0, 1e-3)
    finally:
        slave.terminate()


def test_step_other_than_the_parameter_is_refused_with_a_reason(tiny):
    slave = FmuSlave(tiny["CoarseMesh"], "coarse")
    try:
        slave.setup()
        with pytest.raises(SimulationError, match="failed: coarse: step at t = 0.01 s failed: ValueError: "
                                                  "communication step 0.02 s differs from the parameter step"):
            slave.do_step(0.01, 0.02)
    finally:
        slave.terminate()


class _NamesByShape:
    """Stands in for lark.Lark in fmpy's check of structured variable names and parses one name of each
    shape: the name with every run of digits made one digit. The grammar (identifiers, indices, quoted
    names) takes a run of digits wherever it takes one digit, so a name is valid exactly when its shape
    is. fmpy's Earley parse takes about 9 ms a name, and an FMI 2 build of the paper's body has 38,689 of
    them per FMU (about 7 minutes); they have a few dozen shapes."""

    from lark import Lark as _Lark  # the real parser, taken before the test puts this class in its place

    def __init__(self, *args, **kwargs):
        self._parser, self._seen = self._Lark(*args, **kwargs), {}

    def parse(self, name):
        shape = re.sub(r"[0-9]+", "0", name)
        if shape not in self._seen:
            try:
                self._seen[shape] = (self._parser.parse(shape), None)
            except Exception as exc:  # what fmpy's own loop catches, kept to be raised for each name
                self._seen[shape] = (None, exc)
        tree, exc = self._seen[shape]
        if exc is not None:
            raise exc
        return tree


def test_names_of_each_shape_stand_for_all_of_that_shape():
    from lark import Lark

    grammar = r"""
        name       : part ("." part)*
        part       : letter (letter | digit)* index?
        index      : "[" digit+ "]"
        letter     : "a".."z" | "A".."Z"
        digit      : "0".."9"
        """
    names = _NamesByShape(grammar, start="name")
    assert names.parse("region.Z[10]") is not None and names.parse("region.Z[3]") is not None
    assert len(names._seen) == 1
    with pytest.raises(Exception):
        names.parse("region.9Z[1]")  # a digit first: invalid, as it is for the real parser
    with pytest.raises(Exception):
        Lark(grammar, start="name").parse("region.9Z[1]")


@pytest.mark.parametrize("build", ["paper", "paper2"])
def test_paper_size_fmus_validate(build, request, monkeypatch):
    # 135 port DOFs: 18,225 impedance entries per FMU: one array variable in FMI 3, 18,225 scalars in FMI 2;
    # every check of fmpy's on every variable, the names' grammar on one name of each shape
    import lark

    monkeypatch.setattr(lark, "Lark", _NamesByShape)
    for path in request.getfixturevalue(build).values():
        assert validate_fmu(str(path)) == [], path.name
        assert check_fmu(path, PORTS[path.stem], validate_model=False) == []


@pytest.mark.parametrize("name", list(PORTS))
def test_an_fmu_carries_the_production_schemes_and_none_of_the_comparison_harness(tiny, name):
    # reference/ (the two-level and monolithic harnesses, the port's comparison variants) stays in the tree
    import zipfile

    with zipfile.ZipFile(tiny[name]) as fmu:
        names = fmu.namelist()
        sources = {n: fmu.read(n).decode() for n in names if n.endswith(".py")}
    assert any(n.endswith("models/norton/provider.py") for n in names)
    assert not [n for n in names if "/reference/" in n or n.startswith("reference/")]
    for marker in ("class TwoLevel", "class Monolithic", "class EndConsumer", "class StaticProvider", "static-diagonal"):
        assert not [n for n, text in sources.items() if marker in text], marker


def test_cutting_offers_exactly_the_ports_of_the_fine_mesh(tiny):
    from orchestrator.fmi import read_variables

    def port_variables(path):
        return {(v.name, v.type, v.causality) for v in read_variables(path) if v.name.startswith(("region.", "tool."))}

    assert port_variables(tiny["Cutting"]) == port_variables(tiny["FineMesh"])


def test_terminate_frees_the_instance_and_unloads_its_library_once(tiny, monkeypatch):
    # fmpy's freeInstance unloads the library itself: a second dlclose of the handle read glibc's freed
    # record of it (valgrind), and processes that had run the FMUs aborted at exit
    import fmpy.fmi1

    closed, dlclose = [], fmpy.fmi1.freeLibrary
    monkeypatch.setattr(fmpy.fmi1, "freeLibrary", lambda handle: closed.append(handle) or dlclose(handle))
    slave = FmuSlave(tiny["HapticDevice"], "device")
    handle = slave.fmu.dll._handle
    slave.setup()
    slave.do_step(0.0, STEPS["HapticDevice"])
    slave.terminate()
    assert closed == [handle]


THREE = """
import sys
from orchestrator.fmi import FmuSlave
for name, h in (('CoarseMesh', 0.01), ('FineMesh', 0.001), ('HapticDevice', 0.00025)):
    s = FmuSlave(sys.argv[1] + '/' + name + '.fmu', name)
    s.setup()
    s.do_step(0.0, h)
    s.terminate()
    with open('/proc/self/maps') as maps:
        print(name, 'mapped' if str(s._dir) in maps.read() else 'unloaded')
"""


def test_a_process_that_ran_several_fmus_unloads_them_and_exits_cleanly(tiny):
    # pythonfmu's library, when still loaded at exit, writes to memory freed by its own static
    # destructor (valgrind); glibc keeps the first such library loaded (it defines "unique" symbols).
    # FmuSlave loads a copy that holds no instance first, so every FMU's own library unloads on
    # terminate. Without it: the first FMU's library stays mapped, and about 1 run in 6 aborted.
    for _ in range(3):
        done = subprocess.run([sys.executable, "-c", THREE, str(tiny["CoarseMesh"].parent)], capture_output=True,
                              text=True, timeout=120, env={**os.environ, "PYTHONPATH": str(Path(__file__).resolve().parents[1])})
        assert done.returncode == 0, done.stderr[-500:]
        assert done.stdout.split() == ["CoarseMesh", "unloaded", "FineMesh", "unloaded", "HapticDevice", "unloaded"]


def test_vector_exchange_in_slices_equals_value_by_value(tiny2):
    # the FMI 2 build reads and writes runs of a port's scalars as slices (fmus/fmi2.py)
    fine = FmuSlave(tiny2["FineMesh"], "fine")
    try:
        fine.setup()
        names = [n for n in fine.variables if n.startswith("region.f_eq0[")][:5] + ["region.t0", "tool.position[2]"]
        names += [n for n in fine.variables if n.startswith("region.Z[1,")][:3]
        refs = [fine.vr(n) for n in names]
        values = [0.5 + k for k in range(len(refs))]
        fine.set_values("Real", refs, values)
        assert fine.get_values("Real", refs) == values
        assert fine.get_values("Real", refs[::-1]) == values[::-1]  # any order, any mix
        assert [fine.get_values("Real", [r])[0] for r in refs] == values  # one at a time, the same
        for middle in (1, 3, 1):  # lists alike in length and ends (the facade's plans are kept by those)
            pick = [0, middle, len(refs) - 1]
            assert fine.get_values("Real", [refs[i] for i in pick]) == [values[i] for i in pick]
    finally:
        fine.terminate()


def test_port_blocks_read_and_write_like_single_values(tiny2):
    # The tool port's values live in one array per side (PortVariables.fields): the device's inputs
    # (matrix, vectors and scalars), its outputs (a list), the child's outputs (a list built on first read).
    device, fine = FmuSlave(tiny2["HapticDevice"], "device"), FmuSlave(tiny2["FineMesh"], "fine")
    try:
        device.setup()
        fine.setup()
        inputs = [n for n in device.variables if n.startswith("tool.") and device.variables[n].causality == "input"
                  and device.variables[n].type == "Real"]
        assert len(inputs) == 26 and "tool.t0" in inputs and "tool.Z[3,3]" in inputs
        starts = {n: float(device.variables[n].start) for n in inputs}  # the model description's, one by one
        assert starts["tool.normal[3]"] == 1.0 and sum(starts.values()) == 1.0
        refs = [device.vr(n) for n in inputs]
        values = [0.25 * k for k in range(len(refs))]
        device.set_values("Real", refs[::-1], values[::-1])
        assert device.get_values("Real", refs) == values
        assert [device.get_values("Real", [r])[0] for r in refs[::3]] == values[::3]
        device.set_values("Real", refs, [0.0] * len(refs))
        device.do_step(0.0, 2.5e-4)
        for slave, prefix in ((device, ("tool.f[", "tool.position[", "tool.velocity[", "rendered_force[")),
                              (fine, ("tool.Z[", "tool.f_eq0[", "tool.f_eq1[", "tool.x[", "tool.normal[", "tool.t0",
                                      "tool.H"))):
            names = [n for n in slave.variables if n.startswith(prefix)]
            refs = [slave.vr(n) for n in names]
            together = slave.get_values("Real", refs)
            assert [slave.get_values("Real", [r])[0] for r in refs] == together
            assert slave.get_values("Real", refs[::-2]) == together[::-2]
        assert device.get(["tool.position[3]"])["tool.position[3]"] > 0.04  # the start, above the body
        assert fine.get(["tool.normal[3]"])["tool.normal[3]"] == pytest.approx(1.0)  # the top face
    finally:
        device.terminate()
        fine.terminate()


def test_each_port_variable_alone_agrees_with_its_block():
    # pythonfmu's own paths (its default state saving) use each variable's getter and setter; ours read
    # and write blocks. Both must see the same values. The device facade needs no resources.
    from pythonfmu import Real

    from fmus.build import facade_class

    device = facade_class("HapticDevice", 2)(instance_name="device")
    reals = {vr: v for vr, v in device.vars.items() if isinstance(v, Real)}
    written = {}
    for k, (vr, var) in enumerate(reals.items()):
        if var.causality.name == "input":
            var.setter(0.5 + k)
            written[vr] = 0.5 + k
    assert len(written) == 26  # the tool port's inputs: matrix, vectors, scalars in one block
    assert device.get_real(list(written)) == list(written.values())  # set one by one, read as blocks
    assert [v.getter() for v in reals.values()] == device.get_real(list(reals))  # read one by one, and as blocks


def test_any_list_of_references_reads_and_writes_like_one_at_a_time():
    # The facade plans a list of references as slices of its blocks (whole-array steps); lists that mix
    # runs, reversed runs, repeats and scalars outside any block must read and write as each variable's
    # own getter and setter do.
    from pythonfmu import Real

    from fmus.build import facade_class

    device = facade_class("HapticDevice", 2)(instance_name="device")
    reals = [vr for vr, v in device.vars.items() if isinstance(v, Real)]
    inputs = [vr for vr in reals if device.vars[vr].causality.name == "input"]
    rng = np.random.default_rng(3)
    for trial in range(40):
        start = int(rng.integers(len(reals)))
        refs = reals[start: start + int(rng.integers(1, 12))]  # a run, then jumps, repeats and reversals
        refs += list(rng.choice(reals, size=int(rng.integers(0, 6))))
        refs += refs[::-1][: int(rng.integers(0, 4))]
        assert device.get_real(refs) == [float(device.vars[vr].getter()) for vr in refs], refs
        chosen = list(rng.permutation(inputs)[: int(rng.integers(1, len(inputs)))])
        chosen += sorted(chosen)[:3]  # a repeated reference takes the later value, as one at a time
        values = [float(trial + 0.01 * k) for k in range(len(chosen))]
        device.set_real(chosen, values)
        expected = dict(zip(chosen, values))
        assert [device.vars[vr].getter() for vr in expected] == list(expected.values())


@pytest.mark.parametrize("build, output, kind", [("tiny", "region.f", "Float64"), ("tiny2", "region.f[1]", "Real")])
def test_setting_an_output_is_refused_and_the_unit_left_alone_afterwards(build, output, kind, request):
    # The refusal is a Python exception inside pythonfmu: it returns fmi2Fatal after releasing the
    # unit's Python objects, and its fmi2FreeInstance would release them again (4 of 6 such processes
    # crashed on the next FMU's teardown). After fmi2Fatal FMI allows no call, not even that one: the
    # instance is left as it is, and the process carries on. In a process of its own all the same.
    fmus = request.getfixturevalue(build)
    script = (f"import gc\nfrom orchestrator.fmi import FmuSlave\nfrom orchestrator.errors import SimulationError\n"
              f"fine = FmuSlave(r'{fmus['FineMesh']}', 'fine')\nfine.setup()\nref = [fine.vr('{output}')]\n"
              "try:\n    fine.set_values('Real', ref, [1.0] * fine.count(ref))\n"
              "except SimulationError as exc:\n    print('refused:', exc, '| fatal:', fine.fatal)\n"
              f"fine.terminate()\ngc.collect()\ndevice = FmuSlave(r'{fmus['HapticDevice']}', 'device')\n"
              "device.setup()\ndevice.do_step(0.0, 0.00025)\ndevice.terminate()\ngc.collect()\nprint('carried on')\n")
    done = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=120,
                          env={**os.environ, "PYTHONPATH": str(Path(__file__).resolve().parents[1])})
    assert f"refused: unit fine: setting {kind} values failed" in done.stdout, done.stdout + done.stderr
    assert "| fatal: True" in done.stdout and done.stdout.endswith("carried on\n"), done.stdout + done.stderr[-500:]
    assert done.returncode == 0, done.stderr[-500:]


@pytest.mark.parametrize("build", ["tiny", "tiny2"])
def test_tool_outputs_follow_new_region_data_but_not_a_later_tool_position(build, request):
    fine = FmuSlave(request.getfixturevalue(build)["FineMesh"], "fine")
    try:
        fine.setup()
        fine.set({"region.t0": 0.0, "region.H": 0.01, "region.version": 1})
        set_entry(fine, "region.Z", 1, 5.0) if "region.Z" in fine.variables else fine.set({"region.Z[1,1]": 5.0})

        def f_eq1_z():
            return np.ravel(fine.get(["tool.f_eq1"])["tool.f_eq1"])[2] if "tool.f_eq1" in fine.variables else \
                fine.get(["tool.f_eq1[3]"])["tool.f_eq1[3]"]
        first = (f_eq1_z(), fine.get(["tool.version"]))
        set_entry(fine, "tool.position", 1, 0.013)  # the interval's contact point was chosen already
        assert (f_eq1_z(), fine.get(["tool.version"])) == first
        set_entry(fine, "region.f_eq1", 3, 0.5)  # region data of the interval changed: outputs follow it
        assert f_eq1_z() != first[0]
    finally:
        fine.terminate()
