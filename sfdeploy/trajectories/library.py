"""The benchmark trajectories of SimpleFlight (reference/SIMPLEFLIGHT.md), batched.

All fly at z = 1 m and start at the origin (0, 0, 1):
- figure-eight: p(t) = [cos(2 pi s/T), sin(2 pi s/T) cos(2 pi s/T), 1], s = t + T/4;
  T = 15 s (slow), 5.5 s (normal), 3.5 s (fast);
- pentagram: a five-point star of radius 0.7 m visiting every second vertex along
  straight chords at constant speed (0.5 or 1.0 m/s), after a 1 s run-in from the centre;
- zigzag (random, seeded): per axis, waypoints alternating U(0, 1) and U(-1, 0) m at
  intervals U(1.0, 1.5) s, joined by straight lines;
- polynomial (random, seeded): per axis, chained quintic segments of U(1.5, 4) s with
  random knot position, velocity and acceleration (C2 continuous; speeds up to about 1 m/s).
"""

from __future__ import annotations

import math

import torch

from ..errors import InputError
from .base import PiecewisePolynomial, Trajectory, _as_batched, _finish, piecewise_linear

Z_HEIGHT = 1.0  # m

FIGURE8_PERIODS = {"slow": 15.0, "normal": 5.5, "fast": 3.5}
PENTAGRAM_SPEEDS = {"slow": 0.5, "fast": 1.0}


class FigureEight(Trajectory):
    """The SimpleFlight figure-eight with lap time ``period`` s, flown for ``laps`` laps."""

    def __init__(self, period: float, laps: float = 1.0, batch_size: int = 1):
        self.period = period
        self.lap_time = period
        self.duration = period * laps
        self.batch_size = batch_size
        self.name = "figure8"
        self._k: float | torch.Tensor = 2 * math.pi / period  # rad/s; (B, 1) when merged from several periods

    def position(self, t: torch.Tensor) -> torch.Tensor:
        tt, single = _as_batched(t, self.batch_size)
        phase = tt * self._k + math.pi / 2  # 2 pi (t + T/4) / T
        c = torch.cos(phase)
        p = torch.stack((c, torch.sin(phase) * c, torch.full_like(phase, Z_HEIGHT)), -1)
        return _finish(p, single)

    def velocity(self, t: torch.Tensor, h: float = 0.0) -> torch.Tensor:
        tt, single = _as_batched(t, self.batch_size)
        k = self._k
        phase = tt * k + math.pi / 2
        v = torch.stack((-k * torch.sin(phase), k * torch.cos(2 * phase), torch.zeros_like(phase)), -1)
        return _finish(v, single)

    def acceleration(self, t: torch.Tensor, h: float = 0.0) -> torch.Tensor:
        tt, single = _as_batched(t, self.batch_size)
        k = self._k
        phase = tt * k + math.pi / 2
        a = torch.stack((-k * k * torch.cos(phase), -2 * k * k * torch.sin(2 * phase), torch.zeros_like(phase)), -1)
        return _finish(a, single)

    def merged_with(self, other: Trajectory) -> Trajectory | None:
        """Figure-eights of any periods merge into one with a per-env period (no single lap time)."""
        if not isinstance(other, FigureEight):
            return None
        merged = FigureEight(self.period, batch_size=self.batch_size + other.batch_size)
        merged.duration, merged.lap_time = max(self.duration, other.duration), None
        merged._k = torch.cat([torch.as_tensor(f._k, dtype=torch.float64).expand(f.batch_size, 1)
                               for f in (self, other)])
        return merged


def pentagram(speed: float, laps: float = 1.0, batch_size: int = 1, radius: float = 0.7) -> PiecewisePolynomial:
    """Five-point star at ``speed`` m/s: 1 s run-in from the centre to vertex 0, then chords 0-2-4-1-3-0."""
    order = [0, 2, 4, 1, 3]
    n_chords = int(math.ceil(5 * laps))
    verts = [(radius * math.cos(math.radians(72 * order[i % 5])), radius * math.sin(math.radians(72 * order[i % 5])))
             for i in range(n_chords + 1)]
    chord = 2 * radius * math.sin(math.radians(72))
    times = [0.0, 1.0] + [1.0 + (i + 1) * chord / speed for i in range(n_chords)]
    xs = [0.0] + [v[0] for v in verts]
    ys = [0.0] + [v[1] for v in verts]
    zs = [Z_HEIGHT] * len(xs)
    T = torch.tensor(times, dtype=torch.float64).expand(batch_size, 3, -1)
    V = torch.tensor([xs, ys, zs], dtype=torch.float64).expand(batch_size, 3, -1)
    traj = piecewise_linear(T.contiguous(), V.contiguous(), duration=1.0 + 5 * laps * chord / speed, name="pentagram")
    traj.lap_time = 5 * chord / speed
    return traj


def zigzag(duration: float, batch_size: int = 1, seed: int = 0) -> PiecewisePolynomial:
    """Random zigzag: each of x, y alternates between U(0, 1) and U(-1, 0) m every U(1.0, 1.5) s."""
    g = torch.Generator().manual_seed(seed)
    n = int(math.ceil(duration / 1.0)) + 2
    intervals = 1.0 + 0.5 * torch.rand(batch_size, 2, n, generator=g, dtype=torch.float64)
    times = torch.cat((torch.zeros(batch_size, 2, 1, dtype=torch.float64), intervals.cumsum(-1)), dim=-1)
    mag = torch.rand(batch_size, 2, n, generator=g, dtype=torch.float64)
    sign = torch.where(torch.arange(n) % 2 == 0, 1.0, -1.0).to(torch.float64)
    first = torch.where(torch.rand(batch_size, 2, 1, generator=g) < 0.5, 1.0, -1.0).to(torch.float64)
    vals = torch.cat((torch.zeros(batch_size, 2, 1, dtype=torch.float64), mag * sign * first), dim=-1)
    # z holds 1 m; it reuses x's knot times so all axes have the same number of knots
    times = torch.cat((times, times[:, :1]), dim=1)
    vals = torch.cat((vals, torch.full_like(vals[:, :1], Z_HEIGHT)), dim=1)
    return piecewise_linear(times, vals, duration=duration, name="zigzag")


def quintic_coeffs(p0, v0, a0, p1, v1, a1, T):
    """Coefficients (ascending) of the quintic from (p0, v0, a0) to (p1, v1, a1) over T seconds."""
    T2, T3, T4, T5 = T * T, T**3, T**4, T**5
    c3 = (20 * (p1 - p0) - (8 * v1 + 12 * v0) * T - (3 * a0 - a1) * T2) / (2 * T3)
    c4 = (30 * (p0 - p1) + (14 * v1 + 16 * v0) * T + (3 * a0 - 2 * a1) * T2) / (2 * T4)
    c5 = (12 * (p1 - p0) - 6 * (v1 + v0) * T + (a1 - a0) * T2) / (2 * T5)
    return torch.stack((p0, v0, a0 / 2, c3, c4, c5), dim=-1)


def polynomial(duration: float, batch_size: int = 1, seed: int = 0, extent: float = 0.5,
               max_knot_speed: float = 0.4, max_knot_accel: float = 0.5) -> PiecewisePolynomial:
    """Random chained quintics in x and y (z fixed at 1 m), starting at rest at the origin."""
    g = torch.Generator().manual_seed(seed)
    n = int(math.ceil(duration / 1.5)) + 1
    dur = 1.5 + 2.5 * torch.rand(batch_size, 2, n, generator=g, dtype=torch.float64)
    knots = torch.cat((torch.zeros(batch_size, 2, 1, dtype=torch.float64), dur.cumsum(-1)), dim=-1)

    def draw(scale: float) -> torch.Tensor:
        x = (2 * torch.rand(batch_size, 2, n + 1, generator=g, dtype=torch.float64) - 1) * scale
        x[..., 0] = 0.0
        return x

    p, v, a = draw(extent), draw(max_knot_speed), draw(max_knot_accel)
    c = quintic_coeffs(p[..., :-1], v[..., :-1], a[..., :-1], p[..., 1:], v[..., 1:], a[..., 1:], dur)
    cz = torch.zeros(batch_size, 1, n, 6, dtype=torch.float64)
    cz[..., 0] = Z_HEIGHT
    return PiecewisePolynomial(torch.cat((knots, knots[:, :1]), dim=1), torch.cat((c, cz), dim=1),
                               duration=duration, name="polynomial")


TRAJECTORIES = ("figure8", "pentagram", "zigzag", "polynomial")


def make_trajectory(name: str, speed: str | None = None, *, laps: float = 1.0, duration: float = 20.0,
                    batch_size: int = 1, seed: int = 0) -> Trajectory:
    """A benchmark trajectory by name: figure8 (slow|normal|fast), pentagram (slow|fast), zigzag, polynomial."""
    if name == "figure8":
        speed = speed or "normal"
        if speed not in FIGURE8_PERIODS:
            raise InputError(f"`speed` {speed!r}: figure8 takes {', '.join(FIGURE8_PERIODS)}")
        return FigureEight(FIGURE8_PERIODS[speed], laps=laps, batch_size=batch_size)
    if name == "pentagram":
        speed = speed or "slow"
        if speed not in PENTAGRAM_SPEEDS:
            raise InputError(f"`speed` {speed!r}: pentagram takes {', '.join(PENTAGRAM_SPEEDS)}")
        return pentagram(PENTAGRAM_SPEEDS[speed], laps=laps, batch_size=batch_size)
    if speed is not None:
        raise InputError(f"`speed`: {name} is random and has no speed setting")
    if name == "zigzag":
        return zigzag(duration, batch_size=batch_size, seed=seed)
    if name == "polynomial":
        return polynomial(duration, batch_size=batch_size, seed=seed)
    raise InputError(f"trajectory {name!r}: unknown (known: {', '.join(TRAJECTORIES)})")
