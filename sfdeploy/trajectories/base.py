"""Batched reference trajectories: positions (world ENU, m) as a function of time (s).

A trajectory holds B references (one per environment). ``position(t)`` takes
times of shape (B,) or (B, K) and returns (B, 3) or (B, K, 3). Time 0 is the
start of the trajectory; every trajectory here starts at its ``start`` point.
"""

from __future__ import annotations

import torch


class Trajectory:
    """Base class: subclasses implement :meth:`position`; derivatives default to finite differences."""

    batch_size: int
    duration: float  # s, how long a flight along it lasts
    lap_time: float | None = None  # s, for periodic references
    name: str = "trajectory"

    def position(self, t: torch.Tensor) -> torch.Tensor:
        raise NotImplementedError

    def velocity(self, t: torch.Tensor, h: float = 1e-3) -> torch.Tensor:
        """m/s, central differences of :meth:`position`."""
        return (self.position(t + h) - self.position(t - h)) / (2 * h)

    def acceleration(self, t: torch.Tensor, h: float = 1e-2) -> torch.Tensor:
        """m/s^2, central second differences of :meth:`position`."""
        return (self.position(t + h) - 2 * self.position(t) + self.position(t - h)) / (h * h)

    def start(self) -> torch.Tensor:
        """(B, 3) position at t = 0."""
        return self.position(torch.zeros(self.batch_size, dtype=torch.float64)).float()


def _as_batched(t: torch.Tensor, batch: int) -> tuple[torch.Tensor, bool]:
    """t as (B, K) float64 and whether it was (B,)."""
    t = torch.as_tensor(t, dtype=torch.float64)
    if t.dim() == 0:
        t = t.expand(batch)
    single = t.dim() == 1
    return (t.unsqueeze(-1) if single else t), single


def _finish(p: torch.Tensor, single: bool) -> torch.Tensor:
    return (p.squeeze(-2) if single else p).float()


class PiecewisePolynomial(Trajectory):
    """Per-axis piecewise polynomials (degree d, coefficients ascending in local time).

    knots: (B, A, N+1) segment start times (first is 0), coeffs: (B, A, N, d+1),
    A = 3 axes. Beyond the last knot the position holds the last segment's end value.
    """

    def __init__(self, knots: torch.Tensor, coeffs: torch.Tensor, duration: float, name: str):
        self.knots = knots.double()
        self.coeffs = coeffs.double()
        self.batch_size = knots.shape[0]
        self.duration = duration
        self.name = name

    def position(self, t: torch.Tensor) -> torch.Tensor:
        tt, single = _as_batched(t, self.batch_size)  # (B, K)
        B, A, _ = self.knots.shape
        N = self.coeffs.shape[2]
        tq = tt.unsqueeze(1).expand(B, A, tt.shape[-1]).contiguous()  # (B, A, K)
        tq = tq.clamp(min=0.0).minimum(self.knots[..., -1:])
        seg = (torch.searchsorted(self.knots[..., 1:].contiguous(), tq, right=True)).clamp(max=N - 1)
        tau = tq - self.knots.gather(-1, seg)
        c = self.coeffs.gather(2, seg.unsqueeze(-1).expand(*seg.shape, self.coeffs.shape[-1]))  # (B, A, K, d+1)
        out = torch.zeros_like(tau)
        for k in range(c.shape[-1] - 1, -1, -1):
            out = out * tau + c[..., k]
        return _finish(out.transpose(1, 2), single)  # (B, K, A)


def piecewise_linear(times: torch.Tensor, values: torch.Tensor, duration: float, name: str) -> PiecewisePolynomial:
    """Straight segments between waypoints. times, values: (B, A, N+1) per axis."""
    dt = (times[..., 1:] - times[..., :-1]).clamp_min(1e-9)
    slope = (values[..., 1:] - values[..., :-1]) / dt
    coeffs = torch.stack((values[..., :-1], slope), dim=-1)
    return PiecewisePolynomial(times, coeffs, duration, name)
