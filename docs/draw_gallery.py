"""Draws results/screenshots/: the figures a user of the README's runs sees, to look at after a change of
the figures (issue 39 asked for them to be looked at again) and as a record of what they looked like.

    .venv/bin/python docs/draw_gallery.py     (about 2 minutes; `make fmus` and `make organ`'s FMUs first)

Runs, each a `norton-cosim` command into a temporary folder, BLAS on one thread:
- models/systems/palpation.toml (the demo): signals.png, rates.png, deformed.png;
- models/systems/cutting.toml: deformed.png and deformed.fine0.png (the cut child, no longer active);
- models/systems/organ.toml, its first 1.5 s (the press and the start of the slide): deformed.png, signals.png;
- a sweep of palpation.toml over body.E: summary.png;
and copies the live page's screenshots that tests/test_live.py keeps in results/live/, when there are any.
Writes results/screenshots/README.md with the date and the command of each.
"""

import os
import shutil
import subprocess
import sys
import tempfile
from datetime import datetime, timezone
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
CLI = str(Path(sys.executable).parent / "norton-cosim")
OUT = ROOT / "results" / "screenshots"
RUNS = [  # (name, the command's arguments after `norton-cosim`, figures kept)
    ("palpation", ["run", "models/systems/palpation.toml"], ["signals.png", "rates.png", "deformed.png"]),
    ("cutting", ["run", "models/systems/cutting.toml"], ["deformed.png", "deformed.fine0.png"]),
    ("organ", ["run", "models/systems/organ.toml", "--stop-time", "1.5"], ["deformed.png", "signals.png"]),
    ("sweep", ["sweep", "models/systems/palpation.toml", "--grid", "body.E=3e3,5e3,8e3"], ["summary.png"]),
]


def main():
    env = dict(os.environ, OPENBLAS_NUM_THREADS="1", OMP_NUM_THREADS="1", MKL_NUM_THREADS="1")
    OUT.mkdir(parents=True, exist_ok=True)
    lines = ["# Screenshots", "", "What the README's runs draw, made by `.venv/bin/python docs/draw_gallery.py` "
             "(machine: the development VM). Build products of a run are not kept in git; these are, so that a "
             "change to the figures can be looked at beside the last ones.", "",
             "| file | what | when (UTC) | command |", "|---|---|---|---|"]
    with tempfile.TemporaryDirectory() as folder:
        for name, args, figures in RUNS:
            out = Path(folder) / name
            when = datetime.now(timezone.utc)
            subprocess.run([CLI, *args, "--out", str(out)], check=True, cwd=ROOT, env=env, capture_output=True)
            for figure in figures:
                target = f"{name}.{figure}"
                shutil.copy(out / figure, OUT / target)
                lines.append(f"| [{target}]({target}) | {figure} of {name} | {when:%Y-%m-%d %H:%M} | "
                             f"`norton-cosim {' '.join(args)}` |")
            print(f"{name}: {', '.join(figures)}", flush=True)
    live = ROOT / "results" / "live"
    for shot in sorted(live.glob("page-*.png")):
        when = datetime.fromtimestamp(shot.stat().st_mtime, timezone.utc)
        shutil.copy(shot, OUT / f"live.{shot.name}")
        lines.append(f"| [live.{shot.name}](live.{shot.name}) | the live page in headless Chromium ({shot.stem}) | "
                     f"{when:%Y-%m-%d %H:%M} | `pytest tests/test_live.py` (its browser test) |")
    (OUT / "README.md").write_text("\n".join(lines) + "\n")
    print(f"wrote {OUT}")


if __name__ == "__main__":
    main()
