"""The large body's FMUs, built into a temporary folder, for the benchmarks that run
models/systems/large.toml (its FMUs are not part of `make fmus`: `make large` builds them in the tree)."""

import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
CLI = str(Path(sys.executable).parent / "norton-cosim")
LARGE_SYSTEM = ROOT / "models" / "systems" / "large.toml"
LARGE_CONFIG = ROOT / "models" / "bodies" / "large.toml"


def large_description(folder: Path) -> str:
    """Build models/bodies/large.toml's FMUs into ``folder``/large (a few minutes) and return the text of
    models/systems/large.toml with its FMUs there."""
    out = Path(folder) / "large"
    subprocess.run([CLI, "build", "--config", str(LARGE_CONFIG), "--out", str(out), "--no-validate"], check=True,
                   capture_output=True)
    return LARGE_SYSTEM.read_text().replace("../../fmus/build/large/", f"{out}/")
