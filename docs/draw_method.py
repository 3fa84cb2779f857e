"""Draws docs/method.png: the three levels of the method and the Norton ports between them.

    .venv/bin/python docs/draw_method.py
"""

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
from matplotlib.patches import FancyArrowPatch, FancyBboxPatch  # noqa: E402

LEVELS = [  # (x centre, title, rate, what it holds)
    (1.6, "coarse mesh", "10-100 Hz", "the whole body without\nthe active region\n(K*, M*, C*)"),
    (5.0, "fine mesh", "~1 kHz", "the active child region,\nrefined; its boundary follows\nthe parent's trace"),
    (8.4, "haptic device", "1-8 kHz", "device mass and damping,\nthe operator, unilateral\ncontact at the tool"),
]
PORTS = [  # (from x, to x, port name, what the provider offers, what the consumer returns)
    (2.9, 3.7, "region", "Z, f_eq0, f_eq1\n(n = 3 per shared node)", "port force f"),
    (6.3, 7.1, "tool", "Z, f_eq0, f_eq1, x, normal\n(n = 3 at the contact point)", "tool position, force"),
]


def draw(path: Path) -> Path:
    fig, ax = plt.subplots(figsize=(10, 3.6))
    ax.set(xlim=(0, 10), ylim=(0, 4.4))
    ax.axis("off")
    for x, title, rate, text in LEVELS:
        ax.add_patch(FancyBboxPatch((x - 1.3, 1.0), 2.6, 2.2, boxstyle="round,pad=0.05", fc="#e8f0fa", ec="#2b5d8c"))
        ax.text(x, 2.9, title, ha="center", va="center", fontsize=12, weight="bold")
        ax.text(x, 2.55, rate, ha="center", va="center", fontsize=10, color="#2b5d8c")
        ax.text(x, 1.65, text, ha="center", va="center", fontsize=8.5)
    for x0, x1, name, offer, back in PORTS:
        ax.add_patch(FancyArrowPatch((x0, 2.45), (x1, 2.45), arrowstyle="-|>", mutation_scale=14, color="#b03a2e"))
        ax.add_patch(FancyArrowPatch((x1, 1.75), (x0, 1.75), arrowstyle="-|>", mutation_scale=14, color="#555555"))
        ax.text((x0 + x1) / 2, 4.05, f"Norton port '{name}'", ha="center", fontsize=9.5, weight="bold", color="#b03a2e")
        ax.text((x0 + x1) / 2, 3.6, offer, ha="center", va="center", fontsize=7.5, color="#b03a2e")
        ax.text((x0 + x1) / 2, 0.7, back, ha="center", va="center", fontsize=7.5, color="#555555")
    ax.text(5.0, 0.15, "Each level is an FMU stepping at its own rate. A provider (left) offers its Norton equivalent for "
            "the coming interval: an impedance Z and equivalent forces; the faster consumer (right) steps against it "
            "and returns the port force.", ha="center", fontsize=8, wrap=True)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path


if __name__ == "__main__":
    print(f"wrote {draw(Path(__file__).with_name('method.png'))}")
