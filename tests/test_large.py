"""The large body (models/bodies/large.toml, issue 20): at least 30k parent DOFs, its two regions where
models/systems/large.toml starts the tool, and the description checks against FMUs built for it."""

from pathlib import Path

import pytest

from fmus.build import build_all, load_config
from models.bodyconfig import BodyConfig
from models.units.coarse import pick_region, xy_boxes
from orchestrator.opening import check_units

ROOT = Path(__file__).resolve().parents[1]
CONFIG = ROOT / "models" / "bodies" / "large.toml"
SYSTEM = ROOT / "models" / "systems" / "large.toml"


@pytest.fixture(scope="module")
def large_fmus(tmp_path_factory):
    """CoarseMesh, FineMesh and HapticDevice built for models/bodies/large.toml, once per test run."""
    from tests.conftest import built_once

    def build(folder):
        build_all(load_config(CONFIG), folder, names=["CoarseMesh", "FineMesh", "HapticDevice"], progress=lambda *_: None)

    return built_once(tmp_path_factory, "large", build)


def test_the_large_body_is_thirty_times_the_papers_and_its_description_checks(large_fmus, tmp_path):
    config = load_config(CONFIG)
    layers = BodyConfig.from_dict(config).layers()
    assert layers.parent.n_dofs >= 30_000  # 36,459: 20 x 16 x 8 Hex20 bricks
    start = (0.195, 0.16)  # the description's operator.start, over the first region
    assert pick_region(xy_boxes(layers), -1, start, 0.1) == 0
    text = SYSTEM.read_text()
    assert '"operator.start" = [0.195, 0.16, 0.163]' in text
    (tmp_path / "large.toml").write_text(text.replace("../../fmus/build/large/", f"{large_fmus}/"))
    check_units(tmp_path / "large.toml")


def test_on_the_haptic_loop_the_recorded_tool_path_is_the_operators_at_its_own_time(large_fmus, tmp_path):
    """models/systems/large.toml with --haptic-loop (the device on the wall clock, the large body's master
    behind it or not): each recorded tool position is at the device's own time, so the recorded slide
    follows the operator's path at those times as the deterministic run does at its own; against the
    master's tick it was a staircase ending its slide early, by as much as the master lagged."""
    import numpy as np

    from orchestrator.recorders import read_signals
    from orchestrator.run import run_system

    text = SYSTEM.read_text().replace("../../fmus/build/large/", f"{large_fmus}/")
    # 1.6 s: the press (1 s) and the start of the slide; region 0 alone is prepared (the tool stays over it),
    # its basis of 10 modes (7 s less to build than 40, in a test whose subject is the records' times)
    text = text.replace("stop_time = 3.0", "stop_time = 1.6").replace(
        'parameters = { reduction = "modal", modes = 40 }', 'parameters = { reduction = "modal", modes = 10, prepare = "on_switch" }')
    text = text.replace('fields = ["coarse.field.u", "fine0.field.u", "fine1.field.u"]', "fields = []")
    (tmp_path / "large.toml").write_text(text)
    batch = read_signals(run_system(tmp_path / "large.toml", out=tmp_path / "batch", progress=False) / "signals.csv")
    live = read_signals(run_system(tmp_path / "large.toml", out=tmp_path / "live", progress=False,
                                   execution="haptic-loop") / "signals.csv")
    (hb, b), (hl, a) = batch, live
    x_batch, x_live = b[:, hb.index("device.tool.position[1]")], a[:, hl.index("device.tool.position[1]")]
    own = a[:, hl.index("device.time")]
    assert np.all(np.diff(own) >= 0) and np.all(own >= a[:, 0] - 1e-12)  # the device's time, never behind
    sliding = own >= 1.2  # the slide has begun: x moves
    moved = x_batch[b[:, 0] >= 1.2].max() - x_batch[b[:, 0] >= 1.2].min()
    assert moved > 5e-4
    # the live run's x at its own times against the deterministic run's at the same times: the same to 5 um,
    # a quarter of a millisecond of the slide at about 19 mm/s (measured 1e-7 m; at the master's ticks
    # instead, 4e-5 m for a master at most 3 ms behind, and more the further it falls behind)
    gap = np.abs(x_live[sliding] - np.interp(own[sliding], b[:, 0], x_batch))
    assert gap.max() <= 5e-6, (gap.max(), moved)
