"""thrust_linear_term: the thrust curve is not purely quadratic in rotor speed."""

from __future__ import annotations

import torch

from .base import Effect, EffectInputs, HiddenExample, Param, Plausible
from .fit import FitSpec, FitVehicle, keyed


class ThrustLinearTerm(Effect):
    name = "thrust_linear_term"
    summary = "the thrust curve is not purely quadratic in rotor speed: f = k_f omega^2 + k_lin omega"
    regime = "most visible at low rotor speeds"
    params = {"k_lin": Param(0.0, -1e-2, 1e-2, "N/(rad/s)", plausible=Plausible(
        -0.3, 0.3, "hover_thrust_per_rad_s", "a change of the hover thrust by the fraction"))}
    example = HiddenExample({"k_lin": 2.0e-6}, "agile3d")  # 5 % of hover thrust

    def thrust_add(self, x: EffectInputs) -> torch.Tensor:
        return self.k_lin * x.rotor_speed

    @classmethod
    def fit_spec(cls, vehicle: FitVehicle) -> FitSpec:
        return keyed(cls, (("k_lin", None),), (1e-6,), neutral={"k_lin": 0.0})
