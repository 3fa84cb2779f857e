"""Draws docs/slide.png: the rendered force along the palpation slide, co-simulated and monolithic,
with the fine elements' edges marked (why the force dips there: docs/design.md).

    .venv/bin/python docs/draw_slide.py     (about a minute; unit level, no FMI)
"""

import sys
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from tests.test_region_switch import reference, slide  # noqa: E402  (the test's own two runs)


def draw(path: Path) -> Path:
    _, log, _ = slide()
    ref = reference(len(log))
    fig, ax = plt.subplots(figsize=(8, 3.6))
    pressed = log[:, 0] > 1.0  # the slide, after the 1 s press
    ax.plot(ref[pressed, 1] * 100, ref[pressed, 2] * 1e3, lw=2.5, color="0.75", label="monolithic body (refined, one system, 1 ms)")
    ax.plot(log[pressed, 1] * 100, log[pressed, 2] * 1e3, lw=1.0, color="C0", label="co-simulation (coarse 10 ms, fine 1 ms)")
    for x in (4, 5, 6):
        ax.axvline(x, color="C3", lw=0.8, ls=":")
    ax.text(4.02, ax.get_ylim()[0] + 1, "fine element edges", color="C3", fontsize=8)
    ax.set(xlabel="tool x (cm)", ylabel="rendered force, z (mN)",
           title="A point contact on a discretised surface: softer over element edges")
    ax.legend(fontsize=8, loc="lower right")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path


if __name__ == "__main__":
    print(f"wrote {draw(Path(__file__).with_name('slide.png'))}")
