"""wind: a steady wind with gusts pushing on the airframe."""

from __future__ import annotations

import math

import torch

from .base import Effect, EffectInputs, Param


class Wind(Effect):
    name = "wind"
    summary = ("a steady wind with gusts (Ornstein-Uhlenbeck per axis) pushing on the airframe: "
               "F = c_wind * v_wind")
    regime = "random, independent of the vehicle's own motion"
    params = {
        "mean": Param((0.0, 0.0, 0.0), -30.0, 30.0, "m/s", size=3),
        "gust_std": Param(0.5, 0.0, 30.0, "m/s"),
        "gust_time": Param(1.0, 1e-3, 100.0, "s", doc="gust correlation time"),
        "c_wind": Param(0.01, 0.0, 100.0, "N/(m/s)", doc="force per m/s of wind"),
    }

    def reset(self, batch, device, generator, env_ids=None) -> None:
        n = batch if env_ids is None else len(env_ids)
        mean = torch.as_tensor(self.mean, device=device)
        fresh = mean + torch.randn(n, 3, generator=generator, device=device) * self.gust_std
        if env_ids is None:
            self.wind = fresh
        else:
            self.wind[env_ids] = fresh.to(self.wind.dtype)

    def advance(self, dt, x, generator) -> None:
        if self.wind.dtype != x.v.dtype:
            self.wind = self.wind.to(x.v.dtype)
        a = math.exp(-dt / self.gust_time)
        noise = torch.randn(self.wind.shape, generator=generator, device=self.wind.device, dtype=self.wind.dtype)
        mean = self.tensor("mean", self.wind)
        self.wind = mean + a * (self.wind - mean) + self.gust_std * math.sqrt(1 - a * a) * noise

    def force_world(self, x: EffectInputs) -> torch.Tensor:
        return self.c_wind * self.wind
