"""Flight plans: take-off, hover, the trajectory, hover, landing, as one reference.

Every phase is a reference the controller tracks (the SimpleFlight deployment
flies take-off and landing with the policy tracking a slow reference too).
Take-off and landing follow minimum-jerk profiles.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch

from .base import Trajectory, _as_batched, _finish


def min_jerk(s: torch.Tensor) -> torch.Tensor:
    """Minimum-jerk blend 10 s^3 - 15 s^4 + 6 s^5 of s clamped to [0, 1]."""
    s = s.clamp(0.0, 1.0)
    return s * s * s * (10 - 15 * s + 6 * s * s)


@dataclass
class Phase:
    name: str
    start: float  # s, plan time
    end: float  # s


class FlightPlan(Trajectory):
    """[take-off from ``origin``] -> hover -> ``track`` -> hover [-> landing below the last point].

    ``origin`` (3,) is where the vehicle is at t = 0. With ``takeoff_time`` 0 the plan
    starts directly with the hover at the trajectory start (a vehicle already flying there).
    """

    def __init__(self, track: Trajectory, origin: torch.Tensor | None = None, takeoff_time: float = 0.0,
                 hover_time: float = 0.0, land_time: float = 0.0, land_height: float = 0.03):
        self.track = track
        self.batch_size = track.batch_size
        self.name = track.name
        self.lap_time = track.lap_time
        start = track.start().double()
        self._start = start.unsqueeze(1)  # (B, 1, 3)
        self.origin = start.clone() if origin is None else origin.double().reshape(-1, 3).expand_as(start)
        self.end_point = track.position(torch.full((self.batch_size,), track.duration)).double()
        self.land_point = self.end_point.clone()
        self.land_point[:, 2] = land_height
        self.takeoff_time, self.hover_time, self.land_time = takeoff_time, hover_time, land_time
        t0 = takeoff_time + hover_time
        t1 = t0 + track.duration
        t2 = t1 + hover_time
        self.phases = [Phase("takeoff", 0.0, takeoff_time), Phase("hover", takeoff_time, t0),
                       Phase("track", t0, t1), Phase("hover", t1, t2), Phase("land", t2, t2 + land_time)]
        self.duration = t2 + land_time

    @property
    def track_window(self) -> tuple[float, float]:
        """(start, end) of the tracking phase in plan time, s."""
        return self.phases[2].start, self.phases[2].end

    def phase_at(self, t: float) -> str:
        """The name of the phase at plan time t."""
        for ph in self.phases:
            if ph.start <= t < ph.end:
                return ph.name
        return "done"

    def position(self, t: torch.Tensor) -> torch.Tensor:
        tt, single = _as_batched(t, self.batch_size)
        t0, t1 = self.track_window
        t2 = t1 + self.hover_time
        out = self.track.position((tt - t0).clamp(0.0, self.track.duration)).double()
        # the take-off and landing profiles only where some time falls into them
        first, last = (float(x) for x in tt.aminmax())
        if self.takeoff_time > 0 and first < self.takeoff_time:
            take = self.origin.unsqueeze(1) + (self._start - self.origin.unsqueeze(1)) * min_jerk(
                tt / self.takeoff_time).unsqueeze(-1)
            out = torch.where((tt < self.takeoff_time).unsqueeze(-1), take, out)
        if self.land_time > 0 and last >= t2:
            land = self.end_point.unsqueeze(1) + (self.land_point - self.end_point).unsqueeze(1) * min_jerk(
                (tt - t2) / self.land_time).unsqueeze(-1)
            out = torch.where((tt >= t2).unsqueeze(-1), land, out)
        return _finish(out, single)
