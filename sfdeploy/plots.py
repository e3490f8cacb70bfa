"""Figures: actual against reference path of a flight (PNG)."""

from __future__ import annotations

from pathlib import Path

import numpy as np


def _pyplot():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def plot_path(t: np.ndarray, pos: np.ndarray, ref: np.ndarray, out: str | Path, title: str,
              window: tuple[float, float] | None = None) -> Path:
    """Top view (x-y) of actual vs reference, and x-y error over time; ``window`` shades the scored part."""
    plt = _pyplot()
    fig, (ax0, ax1) = plt.subplots(1, 2, figsize=(11, 4.6), gridspec_kw={"width_ratios": [1.1, 1]})
    ax0.plot(ref[:, 0], ref[:, 1], "k--", lw=1.2, label="reference")
    ax0.plot(pos[:, 0], pos[:, 1], "C0", lw=1.0, label="actual")
    ax0.set_xlabel("x [m]")
    ax0.set_ylabel("y [m]")
    ax0.set_aspect("equal", adjustable="datalim")
    ax0.legend(loc="upper right")
    ax0.set_title(title)
    err = np.linalg.norm(pos[:, :2] - ref[:, :2], axis=-1)
    ax1.plot(t, err * 100, "C3", lw=1.0)
    if window is not None:
        ax1.axvspan(*window, color="0.9", zorder=0, label="scored")
        ax1.legend(loc="upper right")
    ax1.set_xlabel("t [s]")
    ax1.set_ylabel("x-y error [cm]")
    ax1.grid(alpha=0.3)
    return save_figure(fig, out)


def save_figure(fig, out: str | Path, dpi: int = 110) -> Path:
    """Lay out, write (creating the folder) and close a matplotlib figure; returns the path."""
    fig.tight_layout()
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=dpi)
    _pyplot().close(fig)
    return out
