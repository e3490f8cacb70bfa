"""Where the model fails: residuals broken down by flight regime.

Regime variables, one value per averaging block: speed |v| (m/s), height (world z, m; the
ground is z = 0 in motion-capture frames), thrust level (collective rotor thrust / weight),
battery voltage (V, when logged), angular rate |omega| (deg/s) and time in flight (s since
the first block in flight). Each variable is cut into quartile bins; the residual RMS of each
residual group in each bin, against the group's overall RMS, names the regimes where the
error is largest. A variable that hardly varies in the log is left out.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..units import rad_to_deg
from .replay import GROUPS, Replay

MIN_SPAN = {"speed": 0.05, "height": 0.02, "thrust": 0.02, "battery": 0.02, "rate": 5.0, "time": 0.0}
UNITS = {"speed": "m/s", "height": "m", "thrust": "x weight", "battery": "V", "rate": "deg/s", "time": "s"}
LABELS = {"speed": "speed", "height": "height", "thrust": "thrust", "battery": "battery voltage",
          "rate": "angular rate", "time": "time in flight"}


def regime_variables(replay: Replay) -> dict[str, np.ndarray]:
    """Block values of every regime variable that varies enough in this log."""
    m = replay.meas
    out = {
        "speed": replay.blocks(np.linalg.norm(m.v, axis=-1)),
        "height": replay.blocks(m.p[:, 2]),
        "thrust": replay.blocks(replay.collective_thrust / replay.vehicle.weight),
        "rate": replay.blocks(rad_to_deg(np.linalg.norm(m.w, axis=-1))),
    }
    if m.vbat is not None:
        out["battery"] = replay.blocks(m.vbat)
    times = replay.block_times
    out["time"] = times - times[0]
    keep = {}
    for name, x in out.items():
        lo, hi = np.percentile(x, [5, 95])
        if hi - lo >= MIN_SPAN[name]:
            keep[name] = x
    return keep


@dataclass
class RegimeBin:
    """The residual of one group in one bin of one regime variable."""

    group: str
    variable: str
    lo: float
    hi: float
    rms: float
    overall: float
    blocks: int

    @property
    def ratio(self) -> float:
        return self.rms / self.overall if self.overall > 0 else 0.0

    def describe(self) -> str:
        return f"{LABELS[self.variable]} {_fmt(self.lo)}-{_fmt(self.hi)} {UNITS[self.variable]}"

    def to_dict(self) -> dict:
        return {"group": self.group, "variable": self.variable, "lo": self.lo, "hi": self.hi, "rms": self.rms,
                "overall_rms": self.overall, "ratio": self.ratio, "blocks": self.blocks, "unit": UNITS[self.variable]}


def _fmt(x: float) -> str:
    return f"{x:.3g}"


def bins(x: np.ndarray, n: int = 4) -> list[np.ndarray]:
    """Boolean masks of ``n`` quantile bins of ``x`` (equal counts)."""
    order = np.argsort(x, kind="stable")
    masks = []
    for part in np.array_split(order, n):
        m = np.zeros(len(x), dtype=bool)
        m[part] = True
        masks.append(m)
    return masks


def breakdown(variables: dict[str, np.ndarray], residual: np.ndarray, n_bins: int = 4) -> list[RegimeBin]:
    """Residual RMS per group, regime variable and quantile bin. residual: (n_blocks, 6)."""
    rows = []
    for group, ch in GROUPS.items():
        e2 = (residual[:, list(ch)] ** 2).sum(-1)
        overall = float(np.sqrt(e2.mean()))
        for name, x in variables.items():
            for m in bins(x, n_bins):
                if m.any():
                    rows.append(RegimeBin(group, name, float(x[m].min()), float(x[m].max()),
                                          float(np.sqrt(e2[m].mean())), overall, int(m.sum())))
    return rows


def worst(rows: list[RegimeBin]) -> dict[str, RegimeBin]:
    """For each group, the bin with the largest error relative to the group's average."""
    out: dict[str, RegimeBin] = {}
    for r in rows:
        if r.group not in out or r.ratio > out[r.group].ratio:
            out[r.group] = r
    return out


def where_it_shows(variables: dict[str, np.ndarray], contribution: np.ndarray) -> RegimeBin | None:
    """The regime bin where a fitted term's contribution (n_blocks, 6) is largest against its average."""
    if not variables:
        return None
    rows = breakdown(variables, contribution)
    main = max(rows, key=lambda r: r.overall).group  # the group the term changes most
    rows = [r for r in rows if r.group == main and r.overall > 0]
    return max(rows, key=lambda r: r.ratio) if rows else None
