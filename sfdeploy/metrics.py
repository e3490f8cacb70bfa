"""Tracking metrics: MED (mean Euclidean distance in x-y between actual and reference position).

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
    med: float  # m, inf if failed
    max_error: float  # m, largest x-y error in the scored window
    failed: bool
    reason: str = ""


def trial_metrics(pos: np.ndarray, ref: np.ndarray, scored: np.ndarray, checked: np.ndarray | None = None) -> TrialMetrics:
    """pos, ref: (N, 3) m; ``scored``: (N,) mask of samples in the MED; ``checked``: mask for the
    failure rules (default: the same samples)."""
    checked = scored if checked is None else checked
    err_xy = np.linalg.norm(pos[:, :2] - ref[:, :2], axis=-1)
    dev = np.linalg.norm(pos - ref, axis=-1)
    bad = ~np.isfinite(pos).all(axis=-1)
    crash = (pos[:, 2] < CRASH_HEIGHT) | bad
    if (crash & checked).any():
        return TrialMetrics(math.inf, float(np.nanmax(err_xy[checked])), True, "crashed")
    if (dev[checked] > MAX_DEVIATION).any():
        return TrialMetrics(math.inf, float(err_xy[checked].max()), True, "deviated > 1 m")
    return TrialMetrics(float(err_xy[scored].mean()), float(err_xy[scored].max()), False)


@dataclass
class Summary:
    mean: float  # m (inf if every trial failed)
    std: float
    failures: int
    trials: int
    max_error: float

    def format(self) -> str:
        if self.failures == self.trials:
            return "fail"
        text = f"{self.mean:.3f} ({self.std:.3f})"
        return text + (f" ({self.failures}/{self.trials} failed)" if self.failures else "")

    def to_dict(self) -> dict:
        return {"med_mean": self.mean, "med_std": self.std, "failures": self.failures, "trials": self.trials,
                "max_error": self.max_error}


def summarize(trials: list[TrialMetrics]) -> Summary:
    ok = [t.med for t in trials if not t.failed]
    return Summary(
        mean=float(np.mean(ok)) if ok else math.inf,
        std=float(np.std(ok)) if ok else math.inf,
        failures=sum(t.failed for t in trials),
        trials=len(trials),
        max_error=max(t.max_error for t in trials),
    )
