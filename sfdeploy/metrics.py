"""Tracking metrics of a flight against its reference (positions in m, world frame ENU).

- MED x-y (``med``, the paper's headline metric): mean over the scored samples of the
  horizontal distance |p_xy - p_ref,xy|.
- MED 3-D (``med_3d``): mean of the full distance |p - p_ref|; unlike the x-y MED it sees
  a vehicle that flies too high or too low.
- mean altitude error (``z_mean``): mean of z - z_ref, signed (actual minus reference;
  positive = above the reference).
- max altitude error (``z_max``): largest |z - z_ref|.
- max error (``max_error``): largest x-y distance.

A trial fails (MED = inf) when the vehicle crashes (z < 0.1 m) or deviates more
than 1 m from the current reference (3-D), the SimpleFlight termination rules.
Over trials: mean (std) of the finite MEDs and the number of failures.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

CRASH_HEIGHT = 0.1  # m
MAX_DEVIATION = 1.0  # m


@dataclass
class TrialMetrics:
    """One trial's errors in m; the MEDs and altitude errors are inf / NaN when it failed."""

    med: float  # x-y MED, inf if failed
    max_error: float  # largest x-y error in the scored window
    failed: bool
    reason: str = ""
    med_3d: float = math.nan  # 3-D MED, inf if failed
    z_mean: float = math.nan  # mean of z - z_ref (signed)
    z_max: float = math.nan  # largest |z - z_ref|


def trial_metrics(pos: np.ndarray, ref: np.ndarray, scored: np.ndarray, checked: np.ndarray | None = None) -> TrialMetrics:
    """pos, ref: (N, 3) m; ``scored``: (N,) mask of samples in the MED; ``checked``: mask for the
    failure rules (default: the same samples)."""
    checked = scored if checked is None else checked
    err_xy = np.linalg.norm(pos[:, :2] - ref[:, :2], axis=-1)
    dev = np.linalg.norm(pos - ref, axis=-1)
    bad = ~np.isfinite(pos).all(axis=-1)
    crash = (pos[:, 2] < CRASH_HEIGHT) | bad
    if (crash & checked).any():
        return TrialMetrics(math.inf, float(np.nanmax(err_xy[checked])), True, "crashed", math.inf)
    if (dev[checked] > MAX_DEVIATION).any():
        return TrialMetrics(math.inf, float(err_xy[checked].max()), True, "deviated > 1 m", math.inf)
    dz = pos[scored, 2] - ref[scored, 2]
    return TrialMetrics(float(err_xy[scored].mean()), float(err_xy[scored].max()), False,
                        med_3d=float(dev[scored].mean()), z_mean=float(dz.mean()), z_max=float(np.abs(dz).max()))


def flight_errors(m: TrialMetrics | None) -> dict:
    """The errors of a flight for ``--json``, m (docs/conventions.md): the paper's x-y MED (``med_xy_m``,
    also as ``med_m``), the 3-D MED, the signed mean and the largest altitude error, the largest x-y error."""
    if m is None:
        return dict.fromkeys(("med_xy_m", "med_m", "med_3d_m", "z_mean_m", "z_max_m", "max_error_m"))
    return {"med_xy_m": m.med, "med_m": m.med, "med_3d_m": m.med_3d, "z_mean_m": m.z_mean, "z_max_m": m.z_max,
            "max_error_m": m.max_error}


@dataclass
class Summary:
    """Over trials: x-y MED mean (std), failures, largest x-y error, and the mean over the trials that
    completed of the 3-D MED and the altitude errors (m; inf / NaN when every trial failed)."""

    mean: float  # m (inf if every trial failed)
    std: float
    failures: int
    trials: int
    max_error: float
    med_3d: float = math.nan
    med_3d_std: float = math.nan
    z_mean: float = math.nan
    z_max: float = math.nan

    def format(self) -> str:
        """The x-y MED as ``mean (std)``, with the failures."""
        return self._format(self.mean, self.std)

    def format_3d(self) -> str:
        """The 3-D MED as ``mean (std)``, with the failures."""
        return self._format(self.med_3d, self.med_3d_std)

    def _format(self, mean: float, std: float) -> str:
        if self.failures == self.trials:
            return "fail"
        text = f"{mean:.3f} ({std:.3f})"
        return text + (f" ({self.failures}/{self.trials} failed)" if self.failures else "")

    def to_dict(self) -> dict:
        """The JSON form, m: the same names as a flight's (:func:`flight_errors`) with the std beside each MED."""
        return {"med_xy_m": self.mean, "med_m": self.mean, "med_xy_std_m": self.std, "med_3d_m": self.med_3d,
                "med_3d_std_m": self.med_3d_std, "z_mean_m": self.z_mean, "z_max_m": self.z_max,
                "max_error_m": self.max_error, "failures": self.failures, "trials": self.trials}


def summarize(trials: list[TrialMetrics]) -> Summary:
    ok = [t for t in trials if not t.failed]

    def stat(fn, key: str, empty: float) -> float:
        return float(fn([getattr(t, key) for t in ok])) if ok else empty

    return Summary(
        mean=stat(np.mean, "med", math.inf), std=stat(np.std, "med", math.inf),
        failures=sum(t.failed for t in trials), trials=len(trials), max_error=max(t.max_error for t in trials),
        med_3d=stat(np.mean, "med_3d", math.inf), med_3d_std=stat(np.std, "med_3d", math.inf),
        z_mean=stat(np.mean, "z_mean", math.nan), z_max=stat(np.max, "z_max", math.nan),
    )
