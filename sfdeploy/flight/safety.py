"""The safety monitor of the flight loop.

Checked every control period; any failure raises :class:`SafetyStop` and the
loop sends the link's stop command in the same period:
- stale state: no new state sample for more than ``stale_periods`` periods;
- geofence: position outside the box ``[geofence_min, geofence_max]`` (world, m);
- attitude: tilt beyond ``max_tilt_deg`` from level;
- command: a NaN or infinite value from the controller;
- battery: the state's battery reading (``State.vbat``) outside the vehicle's plausible range (0 V, a
  broken sensor).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch

from ..errors import SafetyStop
from ..frames import tilt_angle
from ..links.base import StateSample
from ..types import CTBR
from ..units import rad_to_deg


@dataclass
class SafetyConfig:
    """Limits; the box is in the world frame, m."""

    geofence_min: tuple[float, float, float] = (-3.0, -3.0, -0.2)
    geofence_max: tuple[float, float, float] = (3.0, 3.0, 2.5)
    max_tilt_deg: float = 70.0
    stale_periods: int = 3
    battery_range: tuple[float, float] | None = None  # V; None: not checked

    def to_dict(self) -> dict:
        return {"geofence_min": list(self.geofence_min), "geofence_max": list(self.geofence_max),
                "max_tilt_deg": self.max_tilt_deg, "stale_periods": self.stale_periods,
                "battery_range": None if self.battery_range is None else list(self.battery_range)}


class SafetyMonitor:
    """Stateful checks for one flight with control period ``period`` s."""

    def __init__(self, config: SafetyConfig, period: float):
        self.config = config
        self.period = period
        self._last_sample_time: float | None = None
        self._last_fresh_clock: float | None = None
        self._lo = torch.tensor(config.geofence_min)
        self._hi = torch.tensor(config.geofence_max)

    def check_state(self, sample: StateSample | None, now: float) -> None:
        """``now``: the loop's clock (s). Raises SafetyStop with the reason."""
        c = self.config
        if sample is not None and sample.t_host != self._last_sample_time:
            self._last_sample_time = sample.t_host
            self._last_fresh_clock = now
        if self._last_fresh_clock is None:
            self._last_fresh_clock = now
        age = now - self._last_fresh_clock
        if sample is None or age > c.stale_periods * self.period + 1e-9:
            periods = age / self.period
            raise SafetyStop(f"stale state: no new state for {periods:.1f} control periods "
                             f"(limit {c.stale_periods})")
        s = sample.state
        p = s.p[0].cpu()
        if not bool(torch.isfinite(p).all() & torch.isfinite(s.q).all()):
            raise SafetyStop("state estimate is not finite")
        if bool((p < self._lo).any() or (p > self._hi).any()):
            raise SafetyStop(f"geofence breach at ({p[0]:.2f}, {p[1]:.2f}, {p[2]:.2f}) m, box "
                             f"{tuple(c.geofence_min)}..{tuple(c.geofence_max)}")
        tilt = float(rad_to_deg(tilt_angle(s.q[0])))
        if tilt > c.max_tilt_deg:
            raise SafetyStop(f"attitude limit: tilt {tilt:.0f} deg > {c.max_tilt_deg:.0f} deg")
        if c.battery_range is not None and s.vbat is not None:
            vbat = float(s.vbat[0])
            lo, hi = c.battery_range
            if not (math.isfinite(vbat) and lo <= vbat <= hi):
                raise SafetyStop(f"implausible battery reading {vbat:.2f} V (expected {lo}..{hi} V)")

    def check_command(self, cmd: CTBR) -> None:
        if not bool(cmd.is_finite().all()):
            raise SafetyStop(f"controller produced a non-finite command {cmd.as_tensor()[0].tolist()}")
