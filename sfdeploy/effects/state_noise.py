"""state_noise: the state estimate the controller sees is noisy."""

from __future__ import annotations

import torch

from ..frames import quat_integrate
from ..types import State
from .base import Effect, Param


class StateNoise(Effect):
    name = "state_noise"
    summary = "the state estimate the controller sees is noisy (Gaussian, per component)"
    regime = "everywhere"
    params = {
        "pos_std": Param(0.002, 0.0, 1.0, "m"),
        "vel_std": Param(0.01, 0.0, 10.0, "m/s"),
        "att_std": Param(0.005, 0.0, 1.0, "rad"),
        "rate_std": Param(0.02, 0.0, 10.0, "rad/s"),
    }

    def observe(self, s: State, generator: torch.Generator | None) -> State:
        """Gaussian noise on position (m), velocity (m/s) and body rates (rad/s); a small random rotation
        of the attitude (rad)."""

        def noise(like: torch.Tensor, std: float) -> torch.Tensor:
            return torch.randn(like.shape, generator=generator, device=like.device, dtype=like.dtype) * std

        s.p = s.p + noise(s.p, self.pos_std)
        s.v = s.v + noise(s.v, self.vel_std)
        s.w = s.w + noise(s.w, self.rate_std)
        s.q = quat_integrate(s.q, noise(s.w, self.att_std), 1.0)
        return s
