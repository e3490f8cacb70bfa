"""Figures of the model check: residual against time and against the regime variables (PNG)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..plots import _pyplot, save_figure
from .regimes import LABELS, UNITS, bins
from .replay import GROUPS

_GROUP_UNITS = {"horizontal force": "mN", "vertical force": "mN", "roll/pitch torque": "mN m", "yaw torque": "mN m"}


def _norm(residual: np.ndarray, group: str) -> np.ndarray:
    """Signed residual of a one-axis group, the norm of a two-axis one; in mN or mN m."""
    ch = list(GROUPS[group])
    r = residual[:, ch] * 1e3
    return r[:, 0] if len(ch) == 1 else np.linalg.norm(r, axis=-1)


def plot_residual_time(times: np.ndarray, residuals: dict[str, np.ndarray], train_end: float, out: str | Path,
                       title: str) -> Path:
    """Residual (measured - model) of each group against time; ``residuals`` maps a label (e.g.
    "before", "after") to (n_blocks, 6) block residuals. The held-out part is shaded."""
    plt = _pyplot()
    fig, axes = plt.subplots(len(GROUPS), 1, figsize=(10, 8.5), sharex=True)
    for ax, group in zip(axes, GROUPS):
        for i, (label, res) in enumerate(residuals.items()):
            ax.plot(times, _norm(res, group), f"C{i}", lw=0.9, label=label)
        ax.axvspan(train_end, times[-1], color="0.92", zorder=0, label="held out" if group == "horizontal force" else None)
        kind = "|residual|" if len(GROUPS[group]) > 1 else "residual"
        ax.set_ylabel(f"{group}\n{kind} [{_GROUP_UNITS[group]}]", fontsize=8)
        ax.grid(alpha=0.3)
    axes[0].legend(loc="upper right", fontsize=8, ncol=3)
    axes[0].set_title(title)
    axes[-1].set_xlabel("t [s]")
    return save_figure(fig, out, dpi=100)


def plot_residual_regimes(variables: dict[str, np.ndarray], residual: np.ndarray, out: str | Path,
                          title: str) -> Path:
    """Residual of each group (rows) against each regime variable (columns), with the RMS per quartile."""
    plt = _pyplot()
    names = list(variables)
    fig, axes = plt.subplots(len(GROUPS), len(names), figsize=(2.6 * len(names) + 1, 8.5), squeeze=False)
    for r, group in enumerate(GROUPS):
        y = _norm(residual, group)
        for c, name in enumerate(names):
            ax = axes[r, c]
            x = variables[name]
            ax.plot(x, y, ".", ms=2, color="C0", alpha=0.4)
            centers, rms = [], []
            for m in bins(x):
                centers.append(np.median(x[m]))
                rms.append(np.sqrt(np.mean(y[m] ** 2)))
            ax.plot(centers, rms, "o-", color="C3", lw=1.5, ms=4, label="RMS per quartile")
            ax.grid(alpha=0.3)
            ax.tick_params(labelsize=7)
            if r == len(GROUPS) - 1:
                ax.set_xlabel(f"{LABELS[name]} [{UNITS[name]}]", fontsize=8)
            if c == 0:
                ax.set_ylabel(f"{group} [{_GROUP_UNITS[group]}]", fontsize=8)
    axes[0, -1].legend(loc="upper right", fontsize=7)
    fig.suptitle(title)
    return save_figure(fig, out, dpi=100)

