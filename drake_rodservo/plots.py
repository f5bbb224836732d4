"""Plots of a run: one function per logged quantity, units on the axes (matplotlib, Agg)."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402


def _save(fig, path: Path) -> Path:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def plot_world_shapes(shapes, path, scenario=None, labels=None, title="Rod shapes") -> Path:
    """Rod centerlines in the world plane (m); the first is black, the last red."""
    fig, ax = plt.subplots(figsize=(5, 5))
    n = len(shapes)
    for i, pts in enumerate(shapes):
        pts = np.asarray(pts).reshape(-1, 2)
        color = "k" if i == 0 else ("r" if i == n - 1 else plt.cm.viridis(i / max(n - 1, 1)))
        ax.plot(
            pts[:, 0],
            pts[:, 1],
            color=color,
            lw=2 if i in (0, n - 1) else 1,
            label=labels[i] if labels else None,
        )
    if scenario is not None:
        ax.plot(*scenario.rod.clamp_position, "s", color="0.3", ms=9, label="clamp")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_aspect("equal")
    ax.grid(alpha=0.3)
    ax.set_title(title)
    if labels or scenario is not None:
        ax.legend(fontsize=8)
    return _save(fig, path)
