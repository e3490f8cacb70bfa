"""ground_effect: near the ground the rotor wake is blocked and thrust rises."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import torch

from .base import Effect, EffectInputs, HiddenExample, Param, Plausible
from .fit import FitSpec, FitVehicle, keyed


class GroundEffect(Effect):
    name = "ground_effect"
    summary = ("near the ground the rotor wake is blocked and thrust rises (Cheeseman-Bennett): "
               "T_IGE/T = 1 / (1 - (R / 4z)^2)")
    regime = "height below a few rotor radii"
    params = {
        "rotor_radius": Param(0.023, 1e-3, 1.0, "m", plausible=Plausible(0.1, 1.0, "arm_length",
                                                                            "a fraction of the arm length")),
        "ground_z": Param(0.0, -100.0, 100.0, "m", doc="height of the ground in the world frame"),
    }
    example = HiddenExample({"rotor_radius": 0.023}, "hops")  # +9 % at 2 cm

    def thrust_scale(self, x: EffectInputs) -> torch.Tensor:
        # rotor plane height above ground, clamped at R/2 (factor at most 4/3)
        h = (x.p[:, 2:3] - self.ground_z).clamp_min(self.rotor_radius / 2)
        ratio = self.rotor_radius / (4 * h)
        return (1.0 / (1.0 - ratio * ratio)).expand_as(x.motor_thrust)

    @classmethod
    def fit_spec(cls, vehicle: FitVehicle) -> FitSpec:
        """The rotor radius is free (the ground at z = 0), no larger than the arm (else a far-away
        "ground" fits a thrust scale)."""
        spec = keyed(cls, (("rotor_radius", None),), (0.01,), fixed={"ground_z": 0.0},
                     neutral={"rotor_radius": 1e-3}, grid=(np.array([0.01]), np.array([0.03])))
        top = vehicle.arm_length / 0.01
        return replace(spec, upper=np.minimum(spec.upper, top),
                       start_grid=tuple(np.minimum(g, top) for g in spec.start_grid))
