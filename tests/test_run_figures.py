"""The figures of real runs, as a reader sees them: palpation and organ (cutting's are checked in
test_cutting_system and a sweep's in test_sweep, on the runs they make anyway). Each figure has a title, labelled axes, no tick
labels over each other and legends beside their data; deformed.png's colour bar runs from 0 to the
largest |u| of the nodes drawn, the figure the title states."""

from pathlib import Path

import pytest

from orchestrator.figures import replot_run
from orchestrator.run import run_system
from tests.figure_facts import assert_readable, largest_drawn_mm, largest_mm_in_title, recorded_figures

ROOT = Path(__file__).resolve().parents[1]


def shipped(name, fmus: dict, tmp_path, **replace) -> Path:
    """models/systems/<name>.toml on the FMUs ``fmus`` (unit name -> path), with ``replace``'s texts
    replaced (each must be there)."""
    text = (ROOT / "models" / "systems" / f"{name}.toml").read_text()
    for unit, fmu in fmus.items():
        text = text.replace(f'"../../fmus/build/{unit}.fmu"', f'"{fmu}"')
        text = text.replace(f'"../../fmus/build/organ/{unit}.fmu"', f'"{fmu}"')
    for old, new in replace.items():
        assert old in text, old
        text = text.replace(old, new)
    path = tmp_path / f"{name}.toml"
    path.write_text(text)
    return path


def assert_deformed(facts, layers):
    """deformed.png's colour bar: 0 to the largest |u| drawn (or wider, said in the title, for a body
    barely touched), labelled in mm, as the title states."""
    (low, high, label), = facts["colour_bars"]
    stated = largest_mm_in_title(facts["title"])
    assert low == 0.0 and label == "|u| (mm)"
    drawn = largest_drawn_mm(layers)
    assert stated == pytest.approx(drawn, rel=5e-3), (stated, drawn)  # (the title gives 3 digits)
    if "colours 0-" in facts["title"]:
        assert high > drawn
    else:
        assert high == pytest.approx(drawn, rel=1e-9)


def drawn_layers(folder, with_child=True):
    """(mesh, displacement, cells left out) of the parent's last frame and, if ``with_child``, the newest
    child's, from the run's fields/ (what deformed.png draws)."""
    from orchestrator.fields import in_region, last_frames

    frames = last_frames(folder / "fields")
    parent = frames.pop("coarse.field.u")
    newest = max((t for *_, t in frames.values()), default=None)
    children = [(k, f) for k, f in frames.items() if f[2] == newest]
    if not (with_child and children):
        return [(parent[0], parent[1], None)]
    import tomllib

    key, (mesh, u, _) = children[0]
    region = tomllib.loads((folder / "run.toml").read_text())["units"][key.split(".")[0]]["parameters"]["region_index"]
    hidden = in_region(parent[0].cell_data["region_mask"], int(region))
    return [(parent[0], parent[1], hidden), (mesh, u, None)]


def check_run(folder, names):
    with recorded_figures() as seen:
        replot_run(folder)
    assert set(names) <= set(seen), sorted(seen)
    for name in names:
        assert_readable(name, seen[name])
    return seen


def test_palpation_figures_are_titled_labelled_and_scaled_to_their_data(paper, tmp_path):
    path = shipped("palpation", paper, tmp_path, **{"stop_time = 3.0": "stop_time = 2.0"})
    folder = run_system(path, out=tmp_path / "out", progress=False)
    seen = check_run(folder, ["signals.png", "rates.png", "deformed.png"])
    assert_deformed(seen["deformed.png"], drawn_layers(folder))
    signals = seen["signals.png"]
    assert signals["title"] == "out: recorded signals over 2 s"
    assert signals["legends"] and all(x0 >= 1.0 for x0, *_ in signals["legends"])  # right of their panels
    labels = [p["labels"][1] for p in signals["panels"]]
    assert "device.rendered_force (N)" in labels and "device.tool.position (m)" in labels, labels
    assert seen["rates.png"]["title"].startswith("out: steps per second")


def test_organ_figures_have_ticks_apart_and_the_scale_of_their_data(organ_fmus, tmp_path):
    # long enough to press into a region (its first switch builds that region's matrices)
    fmus = {name: organ_fmus / f"{name}.fmu" for name in ("CoarseMesh", "FineMesh", "HapticDevice")}
    path = shipped("organ", fmus, tmp_path, **{"stop_time = 3.0": "stop_time = 0.8"})
    folder = run_system(path, out=tmp_path / "out", progress=False)
    seen = check_run(folder, ["signals.png", "rates.png", "deformed.png"])
    assert_deformed(seen["deformed.png"], drawn_layers(folder))
    assert largest_mm_in_title(seen["deformed.png"]["title"]) > 0.1  # pressed


def test_a_sweep_that_moves_nothing_recorded_draws_no_summary_and_says_why(tiny, tmp_path, capsys):
    """(A sweep's summary.png itself is checked in tests/test_sweep.py, on the sweep it runs anyway.)"""
    from orchestrator.cli import main
    from tests.test_run import system_text

    path = tmp_path / "system.toml"
    path.write_text(system_text(tiny, 0.01, 0.3))  # the tool never reaches the body
    with recorded_figures() as seen:
        assert main(["sweep", str(path), "--grid", "body.E=3e3,8e3", "--out", str(tmp_path / "still")]) == 0
    assert "no summary.png: no recorded signal's peak or range changed" in capsys.readouterr().out
    assert "summary.png" not in seen
