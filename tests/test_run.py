"""Running a system description end to end through FMI with the master.

    coarse (H = m h) --region-- fine0 (h = 1 ms) --tool-- device (h / 4), the tiny body

The master's run equals the hand-written unit loop (no FMI) at m = 1 and m = 10.
"""

import csv
import json
import tomllib
from pathlib import Path

import numpy as np
import pytest

from models.bodyconfig import BodyConfig
from orchestrator.errors import ScenarioError, SimulationError
from orchestrator.run import run_system
from tests.test_fmu_chain import DEVICE, load_config_from_text, unit_chain
from tests.test_fmus import TINY

h, SUB = 1e-3, 4


# what joins the coarse unit to the child fine0: the Norton port, the hand-over, the release, the switch
PARENT_CHILD = """[[connections]]
ports = ["coarse.region", "fine0.region"]
[[connections]]
ports = ["coarse.handover", "fine0.handover"]
[[connections]]
ports = ["fine0.release", "coarse.release"]
[[connections]]
signal = ["coarse.active_region", "fine0.active_region"]
"""


def system_text(paths, H, stop, fine_params=""):
    start = DEVICE["start"]
    return f"""
stop_time = {stop}
output_interval = {H}
[units.coarse]
fmu = "{paths['CoarseMesh']}"
step = {H}
[units.fine0]
fmu = "{paths['FineMesh']}"
step = {h}
parameters = {{ region_index = 0 {fine_params} }}
active_when = "coarse.active_region == 0"
[units.device]
fmu = "{paths['HapticDevice']}"
step = {h / SUB}
parameters = {{ "operator.start" = [{start[0]}, {start[1]}, {start[2]}], "operator.depth" = {DEVICE['depth']} }}
{PARENT_CHILD}[[connections]]
ports = ["fine0.tool", "device.tool"]
[[connections]]
ports = ["coarse.tool", "device.tool"]
active_when = "coarse.active_region == -1"
[record]
signals = ["device.tool.f", "device.tool.position"]
fields = ["coarse.field.u"]
"""


def units_reference(H, intervals, trajectory=None):
    config = load_config_from_text(TINY)
    log = unit_chain(BodyConfig.from_dict(config), config["width"], intervals, coarse_step=H, with_start=True,
                     trajectory=trajectory)
    return log.reshape(len(log), 6)


def read_signals(folder):
    with open(folder / "signals.csv") as f:
        rows = list(csv.reader(f))
    return rows[0], np.array([[float(x) for x in r] for r in rows[1:]])


@pytest.mark.parametrize("m", [1, 10])
def test_master_run_equals_the_unit_loop(tiny, tmp_path, m):
    H = m * h
    stop = 0.8
    path = tmp_path / "system.toml"
    path.write_text(system_text(tiny, H, stop))
    folder = run_system(path, out=tmp_path / "out", progress=False)
    header, data = read_signals(folder)
    reference = units_reference(H, int(round(stop / H)))
    assert data.shape == (len(reference), 7)
    assert np.abs(reference[:, 2]).max() > 1e-3  # N: the tool pressed the body
    assert np.abs(data[:, 1:] - reference).max() < 1e-9 * np.abs(reference).max()
    for name in ("run.toml", "timing.json", "signals.png", "fields/coarse.field.u.npz"):
        assert (folder / name).stat().st_size > 0
    # the device took its four steps per fine step in one call (fixedInternalStepSize), to the same numbers
    device = json.loads((folder / "timing.json").read_text())["units"]["device"]
    assert device["steps"] == SUB * round(stop / h) and device["calls"] == round(stop / h)
    resolved = tomllib.loads((folder / "run.toml").read_text())  # valid TOML, dotted names kept whole
    assert resolved["units"]["device"]["parameters"]["operator.depth"] == 0.005
    assert resolved["base_tick"] == pytest.approx(h / SUB)


def test_master_run_equals_the_unit_loop_with_a_sliding_tool(tiny, tmp_path):
    # the contact point moves every step: the fine FMU must keep each interval's tool port as it chose
    # it at the interval's start, while the device's later position and force complete the step
    trajectory = Path(__file__).parent / "data" / "slide_tiny.csv"
    H, stop = 10 * h, 0.8
    text = system_text(tiny, H, stop).replace('"operator.depth" = 0.005', f'"operator.csv" = "{trajectory}"')
    path = tmp_path / "system.toml"
    path.write_text(text)
    folder = run_system(path, out=tmp_path / "out", progress=False)
    _, data = read_signals(folder)
    reference = units_reference(H, int(round(stop / H)), trajectory=trajectory)
    assert np.ptp(reference[:, 3]) > 0.004 and np.abs(reference[:, 2]).max() > 1e-3  # slid, pressing
    assert np.abs(data[:, 1:] - reference).max() < 1e-9 * np.abs(reference).max()


def test_runs_never_overwrite_each_other(tiny, tmp_path):
    path = tmp_path / "system.toml"
    path.write_text(system_text(tiny, 0.01, 0.02))
    first = run_system(path, results=tmp_path / "results", progress=False)
    second = run_system(path, results=tmp_path / "results", progress=False)
    assert first != second and first.exists() and second.exists()


def test_swapping_in_the_cutting_unit_runs_to_the_end_and_the_cut_shows(tiny, tmp_path):
    text = system_text(tiny, 0.01, 0.8, fine_params=", cut_force = 0.005").replace(str(tiny["FineMesh"]),
                                                                                 str(tiny["Cutting"]))
    text = text.replace('signals = ["device.tool.f", "device.tool.position"]',
                        'signals = ["device.tool.f", "device.tool.position", "fine0.cut.count"]')
    text = text.replace('fields = ["coarse.field.u"]', 'fields = ["coarse.field.u", "fine0.field.u"]')
    path = tmp_path / "cutting.toml"
    path.write_text(text)
    folder = run_system(path, out=tmp_path / "out", progress=False)
    header, data = read_signals(folder)
    assert data[-1, 0] == pytest.approx(0.8)
    count = data[-1, header.index("fine0.cut.count")]
    assert count > 0
    # the cut shows: the fine field's frames carry the removed elements, which deformed.png leaves out
    import meshio

    from orchestrator.plot import replot

    last = meshio.read(sorted((folder / "fields" / "fine0.field.u").glob("frame_*.vtu"))[-1])
    assert np.concatenate(last.cell_data["removed"]).sum() == count
    assert folder / "deformed.png" in replot(folder)  # drawn again from the frames, cut included


def test_real_time_mode_paces_to_the_wall_clock_and_reports_misses(tiny, tmp_path):
    import json

    path = tmp_path / "system.toml"
    path.write_text(system_text(tiny, 0.01, 0.2))
    folder = run_system(path, out=tmp_path / "out", progress=False, real_time=True)
    timing = json.loads((folder / "timing.json").read_text())
    assert timing["loop_seconds"] >= 0.2  # never ahead of the clock, which starts after the set-up
    assert set(timing["real_time"]["deadline_misses"]) == {"coarse", "fine0", "device"}
    # the set-up (the units' assembly and factoring) is timed apart from the stepping loop
    assert timing["setup_seconds"] > 0 and timing["setup_seconds"] + timing["loop_seconds"] == pytest.approx(
        timing["wall_seconds"])
    assert timing["loop_real_time_factor"] == pytest.approx(0.2 / timing["loop_seconds"])
    device = timing["units"]["device"]  # active through the whole loop
    assert device["active_share"] == pytest.approx(1.0, abs=1e-3)
    assert device["achieved_rate_hz"] == pytest.approx(device["steps"] / device["active_seconds"])
    for name, unit in timing["units"].items():
        assert timing["real_time"]["deadline_misses"].get(name, 0) <= unit["steps"]


class _Lagging:
    """A master seen by the pacer: ``active`` per tick, and the clock always ``lag`` seconds past the tick."""

    def __init__(self, active_at):
        self.active_at, self.active = active_at, frozenset()

    def time_of(self, tick):
        return tick * 1e-3


def test_deadlines_are_counted_only_for_steps_that_ended_there(monkeypatch):
    # fine1 becomes active at tick 3 (the master's active set is then already the next interval's): it did
    # not step to tick 3, so it missed no deadline there; the old count (2,301 misses of 2,300 steps) did
    from types import SimpleNamespace

    import orchestrator.timing as timing

    system = SimpleNamespace(ticks={"fine0": 1, "fine1": 1}, base_tick=1e-3)
    pacer, clock = timing.RealTimePacer(system), [0.0]
    monkeypatch.setattr(timing.time, "perf_counter", lambda: clock[0])
    master = _Lagging({0: {"fine0"}, 1: {"fine0"}, 2: {"fine0"}, 3: {"fine0", "fine1"}, 4: {"fine0", "fine1"},
                       5: {"fine0", "fine1"}})
    for tick in range(6):
        master.active = frozenset(master.active_at[tick])
        clock[0] = master.time_of(tick) + (0.0 if tick == 0 else 0.05)  # 50 ms late after the first tick
        pacer.on_tick(master, tick)
    assert pacer.misses == {"fine0": 5, "fine1": 2}  # fine1 stepped to ticks 4 and 5 only


@pytest.mark.parametrize("drop", [False, True])
def test_a_live_clock_drops_the_time_lost_instead_of_racing_to_pay_it_back(monkeypatch, drop):
    from types import SimpleNamespace

    import orchestrator.timing as timing

    system = SimpleNamespace(ticks={"fine0": 1}, base_tick=1e-3)
    pacer, clock, slept = timing.RealTimePacer(system), [0.0], []
    pacer.drop_lost_time = drop
    monkeypatch.setattr(timing.time, "perf_counter", lambda: clock[0])
    monkeypatch.setattr(timing.time, "sleep", lambda dt: slept.append(dt))
    master = _Lagging({})
    master.active = frozenset({"fine0"})
    pacer.on_tick(master, 0)  # the clock starts
    clock[0] = 0.501  # tick 1 ends half a second late (a region's first touch)
    pacer.on_tick(master, 1)
    clock[0] = 0.5015  # tick 2 takes its usual half tick
    pacer.on_tick(master, 2)
    if drop:  # on from where it is at the clock's pace: tick 2 is early and waits for its time
        assert pacer.dropped == pytest.approx(0.5) and slept == [pytest.approx(0.0005)]
        assert pacer.due(master, 2) == pytest.approx(0.502) and pacer.lags[-1] == 0.0
    else:  # the batch run's clock: tick 2 is 0.4995 s late and runs at once, to catch up
        assert pacer.dropped == 0.0 and slept == [] and pacer.lags[-1] == pytest.approx(0.4995)


def test_a_units_active_time_is_the_wall_time_of_the_ticks_it_was_active(monkeypatch):
    import orchestrator.timing as timing

    clock = [0.0]
    monkeypatch.setattr(timing.time, "perf_counter", lambda: clock[0])
    watch, master = timing.ActiveClock(["coarse", "fine0", "fine1"]), _Lagging({})
    for tick, (at, active) in enumerate([(0.0, {"coarse", "fine0"}), (0.5, {"coarse", "fine0"}),
                                         (1.0, {"coarse", "fine1"}), (1.2, {"coarse", "fine1"})]):
        clock[0] = at
        if active != master.active:
            master.active = frozenset(active)
        watch.on_tick(master, tick)
    clock[0] = 2.0
    watch.close()
    assert watch.seconds == {"coarse": 2.0, "fine0": 1.0, "fine1": 1.0}
    rates = timing.unit_rates(500, watch.seconds["fine1"], 2.0, 1e-3)
    assert rates["achieved_rate_hz"] == 500 and rates["active_share"] == 0.5 and rates["nominal_rate_hz"] == 1000


def test_every_unreadable_fmu_is_reported_at_once(tiny, tmp_path):
    from orchestrator.errors import ScenarioError

    junk = tmp_path / "junk.fmu"
    junk.write_text("not a zip")
    text = system_text(tiny, 0.01, 0.1).replace(str(tiny["FineMesh"]), str(junk)).replace(
        str(tiny["HapticDevice"]), str(junk))
    path = tmp_path / "system.toml"
    path.write_text(text)
    with pytest.raises(ScenarioError) as info:
        run_system(path, out=tmp_path / "out", progress=False)
    units = [p for p in info.value.problems if "not a readable FMU" in p]
    assert any("unit fine0" in p for p in units) and any("unit device" in p for p in units)


def red_pixels(png):
    """Pixels redder than anything in the viridis colour map (the tool tip, a marked region)."""
    import matplotlib.image as mpimg

    rgb = mpimg.imread(png)[..., :3]
    return int(np.count_nonzero(rgb[..., 0] - rgb[..., 1:].max(axis=-1) > 0.2))


def test_deformed_picture_outlines_the_active_region(tiny, tmp_path):
    import zipfile

    import meshio

    from orchestrator.fields import deformed_picture

    with zipfile.ZipFile(tiny["CoarseMesh"]) as z:
        z.extract("resources/fields/field.u.vtu", tmp_path)
    mesh = meshio.read(tmp_path / "resources/fields/field.u.vtu")
    masks = np.concatenate(mesh.cell_data["region_mask"])
    assert set(np.unique(masks)) == {0, 1, 2}  # the tiny body: one parent brick per region, two regions
    u = np.zeros((len(mesh.points), 3))
    plain = deformed_picture(mesh, u, tmp_path / "plain.png")
    marked = deformed_picture(mesh, u, tmp_path / "marked.png", highlight=(masks >> 1) & 1)
    assert red_pixels(plain) == 0 and red_pixels(marked) > 500


def test_run_picture_marks_the_recorded_active_region(tiny, tmp_path):
    text = system_text(tiny, 0.01, 0.05).replace('signals = ["device.tool.f", "device.tool.position"]',
                                                   'signals = ["device.tool.position", "coarse.active_region"]')
    path = tmp_path / "system.toml"
    path.write_text(text)
    folder = run_system(path, out=tmp_path / "out", progress=False)
    assert red_pixels(folder / "deformed.png") > 500 + red_pixels_of_tool_only(tiny, tmp_path)


def red_pixels_of_tool_only(tiny, tmp_path):
    path = tmp_path / "tool_only.toml"
    path.write_text(system_text(tiny, 0.01, 0.05))
    return red_pixels(run_system(path, out=tmp_path / "tool_only", progress=False) / "deformed.png")


def test_units_run_the_models_they_carry_not_the_hosts(tiny, tmp_path):
    # pythonfmu runs every FMU in the host's interpreter: whichever models/ is imported first is the one
    # all of them use. The command line must not import the project's own before the FMUs load theirs.
    import subprocess
    import sys

    path = tmp_path / "system.toml"
    path.write_text(system_text(tiny, 0.01, 0.02))
    script = (f"from orchestrator.cli import main; rc = main(['run', r'{path}', '--out', r'{tmp_path / 'out'}']); "
              "import sys; print(rc, sys.modules['models'].__file__)")
    done = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=300,
                          cwd=str(tmp_path))
    rc, models_file = done.stdout.split()[-2:]
    assert rc == "0" and "/resources/models/" in models_file, done.stdout + done.stderr


def test_the_fine_mesh_in_single_precision_follows_double_and_a_bad_precision_is_named(tiny, tmp_path):
    forces = {}
    for precision in ("double", "single"):
        path = tmp_path / f"{precision}.toml"
        path.write_text(system_text(tiny, 0.01, 0.8, fine_params=f', precision = "{precision}"'))
        header, data = read_signals(run_system(path, out=tmp_path / precision, progress=False))
        forces[precision] = data[:, [header.index(f"device.tool.f[{i}]") for i in (1, 2, 3)]]
    peak = np.abs(forces["double"]).max()
    assert peak > 0.01  # N: the tool presses
    difference = np.abs(forces["single"] - forces["double"]).max()
    assert 0 < difference < 1e-4 * peak  # rounded in float32 (so it is used), and close
    path = tmp_path / "bad.toml"
    path.write_text(system_text(tiny, 0.01, 0.05, fine_params=', precision = "half"'))
    with pytest.raises(ScenarioError, match="precision must be 'double' or 'single', got 'half'"):
        run_system(path, out=tmp_path / "bad", progress=False)


def test_the_command_line_says_how_fast_the_run_went(tiny, tmp_path, capsys):
    import json

    from orchestrator.cli import main

    path = tmp_path / "system.toml"
    path.write_text(system_text(tiny, 0.01, 0.05))
    assert main(["run", str(path), "--out", str(tmp_path / "out")]) == 0
    said = capsys.readouterr().out
    timing = json.loads((tmp_path / "out" / "timing.json").read_text())
    assert f"simulated 0.05 s in {timing['wall_seconds']:.2f} s: set-up {timing['setup_seconds']:.2f} s" in said
    assert f"stepping loop {timing['loop_real_time_factor']:.2f}x real time" in said
    # what came before the set-up (reading the description, loading the FMUs) is said too: it was 12 s of the
    # organ's start, its 66 regions subdivided, while the line said "set-up 1.1 s"
    assert 0 < timing["open_seconds"] and f"{timing['open_seconds']:.2f} s to open the description and its FMUs" in said


def test_run_toml_is_what_ran_and_runs_again_to_the_same_signals(tiny, tmp_path, capsys):
    from orchestrator.cli import main

    (tmp_path / "slide.csv").write_text((Path(__file__).parent / "data" / "slide_tiny.csv").read_text())
    text = system_text(tiny, 0.01, 0.8).replace('"operator.depth" = 0.005', '"operator.csv" = "slide.csv"')
    path = tmp_path / "system.toml"
    path.write_text(text + "[body]\nE = 6e3\n")
    assert main(["run", str(path), "--out", str(tmp_path / "first"), "--stop-time", "0.6"]) == 0
    resolved = tomllib.loads((tmp_path / "first" / "run.toml").read_text())
    assert resolved["stop_time"] == 0.6  # the override, not the description's 0.8
    assert resolved["body"] == {"E": 6e3}
    assert resolved["units"]["device"]["parameters"]["operator.csv"] == str(tmp_path / "slide.csv")  # absolute
    assert {"ports": ["fine0.tool", "device.tool"]} in resolved["connections"]
    assert resolved["record"]["signals"] == ["device.tool.f", "device.tool.position"]
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    (tmp_path / "first" / "run.toml").rename(elsewhere / "run.toml")  # paths in it hold from anywhere
    assert main(["run", str(elsewhere / "run.toml"), "--out", str(tmp_path / "again")]) == 0
    first, again = ((tmp_path / k / "signals.csv").read_text() for k in ("first", "again"))
    assert first == again and len(first.splitlines()) == 1 + 61
    _, data = read_signals(tmp_path / "again")
    assert np.abs(data[:, 1:4]).max() > 1e-3  # N: it pressed the body on the way


@pytest.mark.parametrize("stop, expected", [
    ("0", "stop time 0 s is not after the start time 0 s"), ("-1", "stop time -1 s is not after"),
    ("nan", "stop time must be a finite number of seconds, got nan"),
    ("0.005", "stop time 0.005 s comes before unit coarse's first step ends (0.01 s after the start)")])
def test_a_stop_time_that_cannot_run_is_an_error(tiny, tmp_path, capsys, stop, expected):
    from orchestrator.cli import main

    path = tmp_path / "system.toml"
    path.write_text(system_text(tiny, 0.01, 0.05))
    assert main(["run", str(path), "--out", str(tmp_path / "out"), "--stop-time", stop]) == 2
    err = capsys.readouterr().err
    assert f"--stop-time: {expected}" in err and not (tmp_path / "out").exists()
    if stop == "0.005":  # the same in the description itself
        path.write_text(system_text(tiny, 0.01, 0.005))
        assert main(["run", str(path), "--check-only"]) == 2
        assert expected in capsys.readouterr().err


def test_a_run_keeps_blas_to_one_thread(tiny, tmp_path, monkeypatch):
    from threadpoolctl import threadpool_info, threadpool_limits

    import orchestrator.run as run

    seen = []

    class Watched(run.Master):
        def run(self, *args, **kwargs):
            seen.extend(p["num_threads"] for p in threadpool_info() if p["user_api"] == "blas")
            return super().run(*args, **kwargs)

    monkeypatch.setattr(run, "Master", Watched)
    path = tmp_path / "system.toml"
    path.write_text(system_text(tiny, 0.01, 0.02))
    with threadpool_limits(limits=2):  # the suite's processes keep one (tests/conftest.py)
        run_system(path, out=tmp_path / "out", progress=False)
    assert seen and set(seen) == {1}


def test_a_real_time_run_says_whether_it_kept_up(tiny, tmp_path, capsys):
    import json

    from orchestrator.cli import main

    path = tmp_path / "system.toml"
    path.write_text(system_text(tiny, 0.01, 0.1))
    assert main(["run", str(path), "--out", str(tmp_path / "out"), "--real-time"]) == 0
    said = capsys.readouterr().out
    timing = json.loads((tmp_path / "out" / "timing.json").read_text())
    misses = timing["real_time"]["deadline_misses"]
    if any(misses.values()):
        assert "real time NOT kept: deadlines missed by" in said
        assert f"device {misses['device']:,} of {timing['units']['device']['steps']:,}" in said
    else:
        assert "real time kept: no deadline missed" in said
    assert f"worst lag {timing['real_time']['worst_lag_seconds'] * 1e3:.1f}" in said or "kept: no deadline" in said


def test_each_field_goes_on_its_own_mesh_and_the_picture_shows_the_child_in_its_region(tiny, tmp_path, monkeypatch):
    import zipfile

    import meshio

    import orchestrator.fields as fields

    text = system_text(tiny, 0.01, 0.8).replace('fields = ["coarse.field.u"]',
                                                 'fields = ["coarse.field.u", "fine0.field.u"]')
    text = text.replace('signals = ["device.tool.f", "device.tool.position"]',
                        'signals = ["device.tool.f", "device.tool.position", "coarse.active_region"]')
    path = tmp_path / "system.toml"
    path.write_text(text)
    drawn = {}
    original = fields.deformed_picture

    def spy(mesh, displacement, out, *args, **kwargs):
        drawn.update(mesh=mesh, kwargs=kwargs)
        return original(mesh, displacement, out, *args, **kwargs)

    monkeypatch.setattr(fields, "deformed_picture", spy)
    folder = run_system(path, out=tmp_path / "out", progress=False)
    with zipfile.ZipFile(tiny["FineMesh"]) as z:
        z.extract("resources/fields/field.u.0.vtu", tmp_path)
    fine = meshio.read(tmp_path / "resources/fields/field.u.0.vtu")
    recorded = np.load(folder / "fields" / "fine0.field.u.npz")["values"]
    frames = sorted((folder / "fields" / "fine0.field.u").glob("frame_*.vtu"))
    last = meshio.read(frames[-1])
    assert len(last.points) == len(fine.points)  # the fine mesh, not the coarse one
    n = len(fine.points)
    assert np.array_equal(last.point_data["displacement"], recorded[-1, : 3 * n].reshape(n, 3))
    assert np.abs(recorded[-1]).max() > 1e-5  # m: pressed
    coarse_frames = sorted((folder / "fields" / "coarse.field.u").glob("frame_*.vtu"))
    assert len(meshio.read(coarse_frames[-1]).points) < n  # the tiny body: coarser parent
    # deformed.png: the parent without region 0's cells, the child's fine mesh drawn there
    overlay_mesh, overlay_u, cut = drawn["kwargs"]["overlay"]
    assert cut is None  # a fine mesh has no cut
    assert len(overlay_mesh.points) == n and np.array_equal(overlay_u, recorded[-1])
    masks = np.concatenate(drawn["mesh"].cell_data["region_mask"])
    assert np.array_equal(drawn["kwargs"]["hidden"], masks & 1)
    assert (folder / "deformed.png").stat().st_size > 0


def test_a_small_deformation_is_drawn_exaggerated_and_the_title_says_by_how_much_and_the_colour_range():
    from orchestrator.fields import exaggeration_for

    assert exaggeration_for(0.005, 0.10) == 1.0  # a 5 mm press on a 10 cm body: true scale
    assert exaggeration_for(0.0005, 0.10) == 10.0 and exaggeration_for(0.0002, 0.10) == 20.0
    assert exaggeration_for(0.0, 0.10) == 1.0 and exaggeration_for(1e-9, 0.10) == 5e6


def test_the_colour_scale_does_not_turn_a_touch_into_a_dent():
    from orchestrator.fields import colour_scale_mm

    assert colour_scale_mm(0.01, 0.10) == pytest.approx(0.1)  # 0.01 mm on a 10 cm body: a tenth of the scale
    assert colour_scale_mm(2.0, 0.10) == 2.0


def test_plot_draws_every_figure_of_a_run_again_and_refuses_what_is_not_a_run(tiny, tmp_path, capsys):
    from orchestrator.cli import main

    text = system_text(tiny, 0.01, 0.5).replace('fields = ["coarse.field.u"]', 'fields = ["coarse.field.u", "fine0.field.u"]')
    path = tmp_path / "system.toml"
    path.write_text(text)
    folder = run_system(path, out=tmp_path / "out", progress=False)
    figures = ("signals.png", "rates.png", "deformed.png")
    for name in figures:
        (folder / name).unlink()
    capsys.readouterr()
    assert main(["plot", str(folder)]) == 0
    said = capsys.readouterr().out
    for name in figures:
        assert f"wrote {folder / name}" in said and (folder / name).stat().st_size > 0
    assert main(["plot", str(tmp_path / "nowhere")]) == 2
    assert f"{tmp_path / 'nowhere'}: no such results folder" in capsys.readouterr().err
    (tmp_path / "empty").mkdir()
    assert main(["plot", str(tmp_path / "empty")]) == 2
    assert "neither a run's results" in capsys.readouterr().err


def test_signal_figures_name_units_and_components(tiny, tmp_path):
    import json

    folder = run_system(_written(tmp_path, system_text(tiny, 0.01, 0.05)), out=tmp_path / "out", progress=False)
    units = json.loads((folder / "signals.units.json").read_text())
    assert units == {"device.tool.f": "N", "device.tool.position": "m"}


def _written(tmp_path, text):
    path = tmp_path / "system.toml"
    path.write_text(text)
    return path


def test_a_field_too_short_for_its_mesh_is_not_drawn_on_it(tiny, tmp_path, monkeypatch, capsys):
    import meshio

    import orchestrator.fields as fields

    points = np.zeros((10_000, 3))  # far more nodes than the coarse field has values

    monkeypatch.setattr(fields, "field_mesh", lambda *args: meshio.Mesh(points, [("vertex", np.arange(10_000)[:, None])]))
    folder = run_system(_written(tmp_path, system_text(tiny, 0.01, 0.05)), out=tmp_path / "out", progress=False)
    assert "warning: coarse.field.u has" in capsys.readouterr().err
    assert not (folder / "fields" / "coarse.field.u.pvd").exists() and not (folder / "deformed.png").exists()
    assert (folder / "fields" / "coarse.field.u.npz").is_file()  # the numbers are kept


def test_a_press_outside_every_region_is_rendered_by_the_coarse_mesh_there(tiny, tmp_path):
    """The tiny body's regions cover x, y in 0-2 and 2-4 cm; the tool presses at x = 3, y = 1 cm, over
    neither: the coarse mesh renders it (active region -1), at the place the tool touches, as the
    whole coarse body stepped at the device's step does."""
    from models.fe import Material, RayleighDamping
    from models.units.coarse import WHOLE, CoarseUnit
    from models.units.device import DeviceUnit
    from tests.chains import TOOL_KEYS

    start = (0.03, 0.01, DEVICE["start"][2])
    text = system_text(tiny, 0.01, 1.5).replace(f'"operator.start" = [{DEVICE["start"][0]},',
                                                 f'"operator.start" = [{start[0]},')
    text = text.replace('signals = ["device.tool.f", "device.tool.position"]',
                        'signals = ["device.rendered_force", "coarse.active_region", "coarse.tool.x"]')
    folder = run_system(_written(tmp_path, text), out=tmp_path / "out", progress=False)
    header, data = read_signals(folder)
    force = data[:, [header.index(f"device.rendered_force[{i}]") for i in (1, 2, 3)]]
    active = data[:, header.index("coarse.active_region")]
    assert np.all(active[1:] == WHOLE) and force[:, 2].max() > 0.01  # N: pressed, by the coarse mesh
    touching = force[:, 2] > 1e-3
    contact = data[:, [header.index(f"coarse.tool.x[{i}]") for i in (1, 2)]]
    assert np.allclose(contact[touching], start[:2], atol=1e-3)  # m: under the tool
    # the whole coarse body under the same device, stepped at the device's step
    config = BodyConfig.from_dict(load_config_from_text(TINY))
    body = CoarseUnit(config.layers(), Material(5e3, 0.45, 1000.0), RayleighDamping(2.0, 1e-3), h / SUB,
                      config.to_dict()["width"], region=WHOLE).prepare()
    body.start()
    device = DeviceUnit(h / SUB, **{**DEVICE, "start": start})
    reference = []
    for k in range(int(round(1.5 / (h / SUB)))):
        port = body.tool_outputs(device.x)
        device.set_tool(**{key: port[key] for key in TOOL_KEYS})
        device.step(k * h / SUB)
        body.step(None, device.x, None, device.force)
        if (k + 1) % 40 == 0:
            reference.append(device.rendered_force.copy())
    reference = np.array(reference)
    ours = force[1:]
    assert ours.shape == reference.shape
    rms = np.sqrt(np.mean(np.sum((ours - reference) ** 2, axis=1)) / np.mean(np.sum(reference ** 2, axis=1)))
    assert rms < 0.05


def test_a_contact_the_coarse_mesh_renders_is_warned_of_once(tiny, tmp_path, capsys):
    """Outside every region the coarse mesh renders the contact, at its own resolution: the run says so
    once; pressing in a region, it says nothing."""
    (tmp_path / "inside").mkdir()
    run_system(_written(tmp_path / "inside", system_text(tiny, 0.01, 1.0)), out=tmp_path / "inside" / "out",
               progress=False)
    assert "where no child region is" not in capsys.readouterr().err
    start = (0.025, 0.01, DEVICE["start"][2])  # over neither region of the tiny body
    text = system_text(tiny, 0.01, 1.5).replace(f'"operator.start" = [{DEVICE["start"][0]},',
                                                 f'"operator.start" = [{start[0]},')
    (tmp_path / "outside").mkdir()
    run_system(_written(tmp_path / "outside", text), out=tmp_path / "outside" / "out", progress=False)
    err = capsys.readouterr().err
    assert err.count("the tool touches where no child region is: the coarse mesh renders the contact there") == 1


def test_two_runs_into_one_folder_started_together_one_runs_and_the_other_is_refused(tiny, tmp_path):
    import os
    import subprocess
    import sys

    path = tmp_path / "system.toml"
    path.write_text(system_text(tiny, 0.01, 0.3))
    out = tmp_path / "shared"
    root = Path(__file__).resolve().parents[1]
    command = [sys.executable, "-m", "orchestrator.cli", "run", str(path), "--out", str(out)]
    env = dict(os.environ, PYTHONPATH=str(root))
    runs = [subprocess.Popen(command, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=root, env=env)
            for _ in range(2)]
    done = [(r.wait(timeout=300), r.stderr.read()) for r in runs]
    codes = sorted(code for code, _ in done)
    said = "".join(err for _, err in done)
    assert codes == [0, 2] and "Traceback" not in said, said[-2000:]
    assert "another run is writing into it" in said or "exists and is not empty" in said
    header, data = read_signals(out)
    assert len(data) == round(0.3 / 0.01) + 1 and np.all(np.diff(data[:, 0]) > 0)  # one run's rows, whole
    assert not (out / ".run.lock").exists()  # released


def test_a_run_folder_claimed_by_another_process_is_refused_and_a_dead_claim_is_not(tmp_path):
    import subprocess
    import sys

    from orchestrator.errors import ScenarioError
    from orchestrator.run import claim_folder, release_folder

    folder = tmp_path / "run"
    folder.mkdir()
    holder = subprocess.Popen([sys.executable, "-c", "import fcntl, sys, time; f = open(sys.argv[1], 'a'); "
                               "fcntl.flock(f, fcntl.LOCK_EX); print('held', flush=True); time.sleep(60)",
                               str(folder / ".run.lock")], stdout=subprocess.PIPE, text=True)
    try:
        assert holder.stdout.readline().strip() == "held"
        with pytest.raises(ScenarioError, match="another run is writing into it"):
            claim_folder(folder)
    finally:
        holder.kill()
        holder.wait()
    lock = claim_folder(folder)  # its process gone, its claim went with it
    release_folder(folder, lock)
    assert list(folder.iterdir()) == []
