"""induced_inflow: climbing rotors see a higher inflow and lose thrust."""

from __future__ import annotations

import torch

from .base import Effect, EffectInputs, HiddenExample, Param, Plausible
from .fit import FitSpec, FitVehicle, keyed
from .rotor_drag import rotor_speed_drag


class InducedInflow(Effect):
    name = "induced_inflow"
    summary = ("climbing rotors see a higher inflow and lose thrust: "
               "F_z = -k_z (sum omega) v_body,z")
    regime = "grows with climb/descent speed"
    params = {"k_z": Param(7.55e-7, 0.0, 1e-3, "N/((rad/s)(m/s))", doc="inflow coefficient",
                          plausible=Plausible(0.0, 2.0, "per_rotor_speed", "a deceleration per m/s at hover (1/s)"))}
    example = HiddenExample({"k_z": 1.2e-6}, "climb")  # 2.8 % of hover thrust per m/s

    def force_body(self, x: EffectInputs) -> torch.Tensor:
        return rotor_speed_drag(x, self.k_z, (0.0, 0.0, 1.0))

    @classmethod
    def fit_spec(cls, vehicle: FitVehicle) -> FitSpec:
        return keyed(cls, (("k_z", None),), (1e-6,), neutral={"k_z": 0.0})
