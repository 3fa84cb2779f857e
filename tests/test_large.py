"""The large body (models/bodies/large.toml, issue 20): at least 30k parent DOFs, its two regions where
models/systems/large.toml starts the tool, and the description checks against FMUs built for it."""

from pathlib import Path

from fmus.build import build_all, load_config
from models.bodyconfig import BodyConfig
from models.units.coarse import pick_region, xy_boxes
from orchestrator.opening import check_units

ROOT = Path(__file__).resolve().parents[1]
CONFIG = ROOT / "models" / "bodies" / "large.toml"
SYSTEM = ROOT / "models" / "systems" / "large.toml"


def test_the_large_body_is_thirty_times_the_papers_and_its_description_checks(tmp_path):
    config = load_config(CONFIG)
    layers = BodyConfig.from_dict(config).layers()
    assert layers.parent.n_dofs >= 30_000  # 36,459: 20 x 16 x 8 Hex20 bricks
    start = (0.195, 0.16)  # the description's operator.start, over the first region
    assert pick_region(xy_boxes(layers), -1, start, 0.1) == 0
    fmus = tmp_path / "large"
    build_all(config, fmus, names=["CoarseMesh", "FineMesh", "HapticDevice"], progress=lambda *_: None)
    text = SYSTEM.read_text()
    assert '"operator.start" = [0.195, 0.16, 0.163]' in text
    (tmp_path / "large.toml").write_text(text.replace("../../fmus/build/large/", f"{fmus}/"))
    check_units(tmp_path / "large.toml")
