"""Broken system descriptions and FMUs: one clear message naming file, unit and variable, exit code 2,
never a traceback (`norton-cosim run`). The FMUs are the tiny body's (tests/test_fmus.py).

Each case edits a valid description (tests/test_run.py's system) and lists what the message must say.
A property-based test mutates the valid description at random and asserts the same: a message, no crash.
"""

import shutil
import zipfile

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from orchestrator.cli import main
from orchestrator.description import parse_description
from orchestrator.errors import ScenarioError
from orchestrator.fmi import read_dependencies, read_variables
from orchestrator.rules import resolve
from tests.test_run import system_text

TOOL_SIGNAL = 'signal = ["coarse.active_region", "fine0.active_region"]'


def edit(old, new):
    def apply(text, fmus):
        assert old in text, old
        return text.replace(old, new, 1)
    return apply


def append(extra):
    return lambda text, fmus: text + "\n" + extra + "\n"


def top(extra):  # top-level keys go before the first table
    return lambda text, fmus: extra + "\n" + text


def fmu_swap(unit_fmu, variant):
    def apply(text, fmus):
        return text.replace(str(fmus[unit_fmu]), str(fmus[variant]))
    return apply


CASES = {
    "malformed TOML": (edit("stop_time = 0.05", "stop_time = = 0.05"), ["not valid TOML"]),
    "empty file": (lambda text, fmus: "", ["no [units.NAME] tables", "stop_time is missing"]),
    "unknown top-level key": (top('stoptime = 3'), ["unknown key 'stoptime'"]),
    "unknown key in record": (append('every = 3'), ["[record]: unknown key 'every'"]),
    "unknown unit key": (edit("[units.device]\n", "[units.device]\nrate = 4000\n"), ["unit device", "unknown key 'rate'"]),
    "unit without fmu": (edit('[units.device]\nfmu = ', '[units.device]\nfmu_file = '),
                         ["unit device", "'fmu' must name an FMU file"]),
    "unit without step": (edit("step = 0.00025\n", ""), ["unit device", "'step'", "missing"]),
    "step as text": (edit("step = 0.00025", 'step = "fast"'), ["unit device: step", "must be a number"]),
    "negative step": (edit("step = 0.00025", "step = -0.00025"), ["unit device: step", "must be positive"]),
    "zero step": (edit("step = 0.00025", "step = 0"), ["unit device: step", "must be positive"]),
    "non-integer step ratio": (edit("step = 0.001\n", "step = 0.0003\n"),
                               ["unit fine0: step 0.0003 s is not a whole multiple of the base tick 0.00025 s"]),
    "stop before start": (top("start_time = 1.0"), ["stop_time 0.05 is not after start_time 1.0"]),
    "no stop time": (edit("stop_time = 0.05\n", ""), ["stop_time is missing"]),
    "zero output interval": (edit("output_interval = 0.01", "output_interval = 0"), ["output_interval", "positive"]),
    "real_time not a boolean": (top('real_time = "yes"'), ["real_time must be true or false"]),
    "unknown unit in a connection": (edit(TOOL_SIGNAL, 'signal = ["ghost.x", "fine0.active_region"]'),
                                     ["connection 4", "unknown unit 'ghost'"]),
    "unknown variable in a connection": (edit(TOOL_SIGNAL, 'signal = ["device.tool.nope", "fine0.active_region"]'),
                                         ["unit device", "no output 'tool.nope'"]),
    "signal into an output": (append('[[connections]]\nsignal = ["device.tool.position", "coarse.active_region"]'),
                              ["unit coarse: active_region is output, not an input"]),
    "connection to itself": (append('[[connections]]\nsignal = ["coarse.energy", "coarse.tool.position"]'),
                             ["joins unit coarse to itself"]),
    "both ports and signal": (append('[[connections]]\nports = ["a.b", "c.d"]\nsignal = ["a.b", "c.d"]'),
                              ["must have exactly one of 'ports' or 'signal'"]),
    "provider to provider": (append('[[connections]]\nports = ["coarse.region", "fine0.tool"]'),
                             ["coarse.region and fine0.tool are both providers"]),
    "ports of different names": (append('[[connections]]\nports = ["fine0.tool", "coarse.release"]'),
                                 ["fine0.tool is a Norton port (it has f_eq0) but coarse.release is not"]),
    "input left unconnected": (edit("[[connections]]\n" + TOOL_SIGNAL, ""),
                               ["unit fine0: input active_region is not connected"]),
    "a vector input left unconnected": (edit('[[connections]]\nports = ["coarse.tool", "device.tool"]\nactive_when = "coarse.active_region == -1"\n', ""),
                                        ["unit coarse: input tool.position is not connected",
                                         "unit coarse: input tool.f is not connected"]),
    "two sources for one input": (append('[[connections]]\nsignal = ["coarse.energy", "device.tool.t0"]'),
                                  ["unit device: input tool.t0 has two sources"]),
    "one entry of an FMI 3 array": (append('[[connections]]\nsignal = ["coarse.energy", "device.tool.Z[1,1]"]'),
                                    ["unit device: no input 'tool.Z[1,1]' (did you mean 'tool.Z'?)"]),
    "an array to a scalar": (append('[[connections]]\nsignal = ["coarse.port_force_total", "device.tool.t0"]'),
                             ["coarse.port_force_total is an array of shape [3] but device.tool.t0 is a scalar"]),
    "unknown parameter": (edit("region_index = 0", "region_index = 0, stiffness = 3"),
                          ["unit fine0: no parameter 'stiffness'"]),
    "parameter that is an output": (edit("region_index = 0", "region_index = 0, energy = 3"),
                                    ["unit fine0: energy is output, expected parameter or input"]),
    "bad activation condition": (edit('active_when = "coarse.active_region == 0"', 'active_when = "coarse.active_region = 0"'),
                                 ["unit fine0: active_when must read 'unit.variable == integer'"]),
    "activation on an unknown unit": (edit('active_when = "coarse.active_region == 0"', 'active_when = "ghost.x == 0"'),
                                      ["unit fine0: active_when names unknown unit 'ghost'"]),
    "record an unknown signal": (edit('signals = ["device.tool.f", "device.tool.position"]', 'signals = ["device.nope"]'),
                                 ["unit device: nothing named 'nope' to record"]),
    "connections not a list": (lambda text, fmus: "connections = 5\n" + text.replace("[[connections]]", "[[other]]"),
                               ["connections must be a list of tables"]),
    "record signals not a list": (edit('signals = ["device.tool.f", "device.tool.position"]', 'signals = "device.tool.f"'),
                                  ["record.signals must be a list"]),
    "name that is a path": (top('name = "../../elsewhere"'), ["name", "letters, digits"]),
    "missing FMU file": (edit('[units.device]\nfmu = "', '[units.device]\nfmu = "/nonexistent/'),
                         ["unit device: FMU file /nonexistent/", "does not exist, nor does its folder /nonexistent",
                          "relative to the description's folder"]),
    "file that is not a zip": (fmu_swap("HapticDevice", "junk"), ["unit device", "not a readable FMU"]),
    "zip that is not an FMU": (fmu_swap("HapticDevice", "plain_zip"), ["unit device", "not a readable FMU"]),
    "FMU for another platform": (fmu_swap("HapticDevice", "win64_only"),
                                 ["unit device", "no binary for x86_64-linux", "x86_64-windows"]),
    "model description that does not parse": (fmu_swap("HapticDevice", "broken_xml"),
                                              ["unit device", "not a readable FMU"]),
    "FMU with a path outside its folder": (fmu_swap("HapticDevice", "zip_slip"),
                                           ["unit device", "unsafe path", "../"]),
}

COARSE_PARAMETERS = '[units.coarse]\nparameters = { E = -5e3 }\nfmu = "'
# what a unit would refuse when it initializes: found by the check, before anything is built
UNIT_CASES = {
    "Poisson's ratio 0.5": (edit("region_index = 0", "region_index = 0, nu = 0.5"),
                            ["unit fine0", "Poisson's ratio nu must lie in (-1, 0.5), got 0.5"]),
    "negative Young's modulus": (edit('[units.coarse]\nfmu = "', COARSE_PARAMETERS),
                                 ["unit coarse", "E = -5000.0 is below its declared minimum 0"]),
    "zero Young's modulus": (edit('[units.coarse]\nfmu = "', COARSE_PARAMETERS.replace("-5e3", "0.0")),
                             ["unit coarse", "Young's modulus E must be positive, got 0.0 Pa"]),
    "negative damping": (edit("region_index = 0", "region_index = 0, beta = -1e-3"),
                         ["unit fine0", "beta = -0.001 is below its declared minimum 0"]),
    "region that does not exist": (edit("region_index = 0", "region_index = 3"),
                                   ["unit fine0", "region_index = 3 is above its declared maximum 1"]),
    "unknown operator preset": (edit('"operator.depth"', '"operator.preset" = "poke", "operator.depth"'),
                                ["unit device", "unknown operator preset 'poke'", "press-and-slide"]),
    "unknown prepare": (edit("region_index = 0", 'region_index = 0, prepare = "later"'),
                        ["unit fine0", "prepare must be one of all, on_switch, got 'later'"]),
    "unknown outside": (edit('[units.coarse]\nfmu = "', '[units.coarse]\nparameters = { outside = "both" }\nfmu = "'),
                        ["unit coarse", "outside must be one of auto, own, whole, got 'both'"]),
    "unknown precision": (edit("region_index = 0", 'region_index = 0, precision = "half"'),
                          ["unit fine0", "precision must be 'double' or 'single', got 'half'"]),
    "FMU path with a NUL byte": (edit('[units.device]\nfmu = "', '[units.device]\nfmu = "\\u0000'),
                                 ["unit device: 'fmu' = ", "is not a usable path"]),
    "trajectory path with a NUL byte": (edit('"operator.depth"', '"operator.csv" = "a\\u0000b.csv", "operator.depth"'),
                                        ["unit device: operator.csv = ", "is not a usable path"]),
    "missing trajectory file": (edit('"operator.depth"', '"operator.csv" = "nope.csv", "operator.depth"'),
                                ["unit device", "operator.csv: no such file", "nope.csv",
                                 "relative to the description's folder"]),
    "unreadable trajectory file": (edit('"operator.depth"', '"operator.csv" = "bad.csv", "operator.depth"'),
                                   ["unit device", "bad.csv: a trajectory needs >= 2 rows of time,x,y,z"]),
    "body parameter no unit has": (append("[body]\nstiffness = 3"), ["[body]: no unit has a parameter 'stiffness'"]),
    "body parameter out of range": (append("[body]\nnu = 0.7"),
                                    ["unit coarse: nu = 0.7 is above its declared maximum 0.5",
                                     "unit fine0: nu = 0.7 is above"]),
}
CASES.update(UNIT_CASES)
# one root cause, one line
ONE_LINE_CASES = {
    "typo in a connection": (edit('"fine0.active_region"]', '"fine0.active_regoin"]'),
                             ["unit fine0: no input 'active_regoin' (did you mean 'active_region'?)"]),
    "one missing FMU named by two units": (
        lambda text, fmus: text.replace(str(fmus["CoarseMesh"]), "/nonexistent/x.fmu").replace(str(fmus["FineMesh"]),
                                                                                                "/nonexistent/x.fmu"),
        ["units coarse, fine0: FMU file /nonexistent/x.fmu does not exist"]),
    "an FMU file that is not there": (lambda text, fmus: text.replace(str(fmus["FineMesh"]), str(fmus["FineMesh"].parent / "Cutting2.fmu")
                                                             ).replace("Cutting2.fmu", "Cutting.fmu.missing"),
                             ["unit fine0: FMU file", "does not exist (a path is relative"]),
}
CASES.update(ONE_LINE_CASES)


@pytest.fixture(scope="module")
def fmus(tiny, tmp_path_factory):
    folder = tmp_path_factory.mktemp("broken_fmus")
    out = dict(tiny)
    out["junk"] = folder / "junk.fmu"
    out["junk"].write_text("not a zip at all")
    out["plain_zip"] = folder / "plain.fmu"
    with zipfile.ZipFile(out["plain_zip"], "w") as z:
        z.writestr("readme.txt", "an archive, but no modelDescription.xml")

    def rewrite(name, change):
        path = folder / f"{name}.fmu"
        with zipfile.ZipFile(tiny["HapticDevice"]) as src, zipfile.ZipFile(path, "w") as dst:
            for item in src.infolist():
                for new_name, data in change(item.filename, src.read(item.filename)):
                    dst.writestr(new_name, data)
        out[name] = path

    rewrite("win64_only", lambda n, d: [] if n.startswith(("binaries/linux64/", "binaries/x86_64-linux/")) else [(n, d)])
    rewrite("broken_xml", lambda n, d: [(n, d[: len(d) // 2] if n == "modelDescription.xml" else d)])
    rewrite("zip_slip", lambda n, d: [(n, d)] + ([("../outside.txt", b"escaped")] if n == "modelDescription.xml" else []))
    return out


def run_broken(tmp_path, capsys, fmus, change, check_only=True):
    path = tmp_path / "broken.toml"
    path.write_text(change(system_text(fmus, 0.01, 0.05), fmus))
    (tmp_path / "bad.csv").write_text("time,x,y,z\n0,0.01,0.02,0.03\n")  # one row: too short
    rc = main(["run", str(path), "--out", str(tmp_path / "out")] + (["--check-only"] if check_only else []))
    err = capsys.readouterr().err
    return rc, err, path


@pytest.mark.parametrize("case", list(CASES))
def test_broken_description_gives_one_clear_message(case, fmus, tmp_path, capsys):
    change, expected = CASES[case]
    rc, err, path = run_broken(tmp_path, capsys, fmus, change)
    assert rc == 2 and "Traceback" not in err
    assert err.startswith("error: ") and str(path) in err
    for text in expected:
        assert text in err, f"{text!r} not in {err!r}"


@pytest.mark.parametrize("case", list(ONE_LINE_CASES))
def test_one_root_cause_gives_one_line(case, fmus, tmp_path, capsys):
    rc, err, _ = run_broken(tmp_path, capsys, fmus, ONE_LINE_CASES[case][0])
    assert rc == 2 and len(err.strip().splitlines()) == 1, err


def test_an_fmu_not_built_yet_is_named_with_how_to_build_it(fmus, tmp_path, capsys):
    from orchestrator.description import missing_fmu

    (tmp_path / "build").mkdir()
    assert "is not built yet (`make fmus` or `norton-cosim build --out" in missing_fmu(tmp_path / "build" / "FineMesh.fmu")
    assert "not built" not in missing_fmu(tmp_path / "build" / "Other.fmu")  # not ours: the path is wrong


@pytest.mark.parametrize("case", list(UNIT_CASES))
def test_a_run_refuses_what_a_unit_would_before_setting_up(case, fmus, tmp_path, capsys):
    change, expected = UNIT_CASES[case]
    rc, err, path = run_broken(tmp_path, capsys, fmus, change, check_only=False)
    assert rc == 2 and "Traceback" not in err
    for text in expected:
        assert text in err, f"{text!r} not in {err!r}"
    assert not (tmp_path / "out").exists()  # refused before the run folder was made


# what a run refused only at t = 0 (or never) before, each now refused before t = 0 by --check-only too
AT_START = {
    "a port consumer slower than its provider": (edit("step = 0.001\n", "step = 0.02\n"),
                                                 "the consumer of a Norton port (here fine0) steps at least as often"),
    "an operator's depth in mm": (edit('"operator.depth" = 0.005', '"operator.depth" = 5'),
                                  "beyond any haptic device's reach"),
    "a trajectory CSV in mm without saying so": (
        edit('"operator.depth" = 0.005', '"operator.csv" = "mm.csv"'), "beyond any haptic device's reach"),
    # within a device's reach, but not of this body: through it (a depth in cm), or beside it
    "a press through the whole body": (edit('"operator.depth" = 0.005', '"operator.depth" = 0.5'),
                                       "below the bottom of the body of unit coarse (z = 0 m), through its whole"),
    "a path far from the body": (edit('"operator.depth" = 0.005', '"operator.csv" = "far.csv"'),
                                 "farther than the body's size"),
}


@pytest.mark.parametrize("case", list(AT_START))
def test_check_only_refuses_what_a_run_refuses_at_the_start_with_the_same_message(case, fmus, tmp_path, capsys):
    change, expected = AT_START[case]
    (tmp_path / "mm.csv").write_text("time,x,y,z\n0,35,40,43\n1,45,40,43\n")
    (tmp_path / "far.csv").write_text("time,x,y,z\n0,0.5,0.4,0.043\n1,0.55,0.4,0.043\n")
    checked = run_broken(tmp_path, capsys, fmus, change, check_only=True)
    ran = run_broken(tmp_path, capsys, fmus, change, check_only=False)
    for rc, err, _ in (checked, ran):
        assert rc == 2 and "Traceback" not in err and expected in err, err
    assert checked[1].splitlines()[0] == ran[1].splitlines()[0]  # the same first line, both ways
    assert not (tmp_path / "out").exists()  # the run refused before its folder was made


def test_the_valid_description_passes_the_check(fmus, tmp_path, capsys):
    rc, err, _ = run_broken(tmp_path, capsys, fmus, lambda text, fmus: text)
    assert rc == 0 and err == ""
    assert not (tmp_path / "out").exists()  # a check writes nothing


def test_a_trajectory_file_is_found_relative_to_the_description(fmus, tmp_path, capsys, monkeypatch):
    (tmp_path / "path.csv").write_text("time,x,y,z\n0,0.01,0.01,0.025\n1,0.01,0.01,0.02\n")
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    monkeypatch.chdir(elsewhere)  # not where the description is
    rc, err, _ = run_broken(tmp_path, capsys, fmus, edit('"operator.depth"', '"operator.csv" = "path.csv", "operator.depth"'))
    assert rc == 0 and err == ""


def test_units_given_different_materials_are_warned_of(fmus, tmp_path, capsys):
    change = edit('[units.coarse]\nfmu = "', COARSE_PARAMETERS.replace("-5e3", "8e3"))
    rc, err, _ = run_broken(tmp_path, capsys, fmus, change)
    assert rc == 0
    assert "warning: the units model different bodies: E is coarse 8000, fine0 5000" in err


def test_body_parameters_reach_every_unit_that_has_them(fmus, tmp_path, capsys):
    from orchestrator.opening import check_system, start_values

    path = tmp_path / "body.toml"
    path.write_text(system_text(fmus, 0.01, 0.05, ", E = 9e3") + "[body]\nE = 8e3\nnu = 0.4\n")
    desc, system = check_system(path)
    assert start_values(desc, system, "coarse")["E"] == 8e3 and start_values(desc, system, "coarse")["nu"] == 0.4
    assert start_values(desc, system, "fine0")["E"] == 9e3  # a unit's own value wins
    assert start_values(desc, system, "fine0")["nu"] == 0.4
    assert "E" not in start_values(desc, system, "device")  # the device has no such parameter
    rc, err, _ = run_broken(tmp_path, capsys, fmus, append("[body]\nE = 8e3"))
    assert rc == 0 and err == ""  # one body: no warning


# --- property-based: random mutations of the valid description never crash ----------------------
def _values():
    scalars = st.one_of(st.none(), st.booleans(), st.integers(-10**6, 10**6), st.floats(allow_nan=True),
                        st.text(max_size=12), st.sampled_from(["coarse.x", "device.tool", "a.b.c", "..", "", "fine0"]))
    return st.recursive(scalars.filter(lambda v: v is not None), lambda inner: st.one_of(
        st.lists(inner, max_size=3), st.dictionaries(st.text(max_size=6), inner, max_size=3)), max_leaves=6)


def _paths(node, prefix=()):
    out = [prefix] if prefix else []
    if isinstance(node, dict):
        for k, v in node.items():
            out += _paths(v, prefix + (k,))
    elif isinstance(node, list):
        for i, v in enumerate(node):
            out += _paths(v, prefix + (i,))
    return out


def _mutate(data, draw, count):
    """Up to ``count`` random edits: delete an entry, replace it by any value, or add a new one beside it."""
    import copy

    data = copy.deepcopy(data)
    for _ in range(count):
        paths = _paths(data)
        if not paths:
            break
        path = draw(st.sampled_from(paths))
        op, value = draw(st.sampled_from(["delete", "replace", "add"])), draw(_values())
        parent = data
        for key in path[:-1]:
            parent = parent[key]
        if op == "delete":
            del parent[path[-1]]
        elif op == "replace":
            parent[path[-1]] = value
        elif isinstance(parent, dict):
            parent[draw(st.text(min_size=1, max_size=8))] = value
        else:
            parent.append(value)
    return data


# health checks about generation speed and size are no verdict on the code (a loaded CI machine trips them)
@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture,
                                                                  HealthCheck.too_slow, HealthCheck.data_too_large])
@given(data=st.data(), count=st.integers(1, 4))
def test_mutated_descriptions_never_crash(fmus, tmp_path, data, count):
    import tomllib

    base = tomllib.loads(system_text(fmus, 0.01, 0.05))
    variables = {u: read_variables(fmus[k]) for u, k in (("coarse", "CoarseMesh"), ("fine0", "FineMesh"),
                                                          ("device", "HapticDevice"))}
    dependencies = {u: read_dependencies(fmus[k]) for u, k in (("coarse", "CoarseMesh"), ("fine0", "FineMesh"),
                                                                ("device", "HapticDevice"))}
    mutated = _mutate(base, data.draw, count)
    try:
        desc = parse_description(mutated, tmp_path / "mutated.toml")
        units = {u: variables[u] for u in desc.units if u in variables}
        if set(units) == set(desc.units):
            resolve(desc, units, {u: dependencies[u] for u in units})
    except ScenarioError as exc:
        assert exc.problems and all(str(tmp_path / "mutated.toml") in p for p in exc.problems)
