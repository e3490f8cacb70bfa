"""com_offset: the centre of mass is not at the rotor centre, so thrust makes a torque."""

from __future__ import annotations

import torch

from .base import Effect, EffectInputs, HiddenExample, Param, Plausible
from .fit import FitSpec, FitVehicle, keyed


class ComOffset(Effect):
    name = "com_offset"
    summary = "the centre of mass is not at the rotor centre: thrust makes a torque -r_com x F"
    regime = "constant torque that grows with thrust"
    params = {"offset": Param((0.0, 0.0, 0.0), -0.5, 0.5, "m", size=3, doc="CoM position in FLU",
                              plausible=Plausible(-0.3, 0.3, "arm_length", "a fraction of the arm length"))}
    example = HiddenExample({"offset": [0.002, -0.0015, 0.0]}, "agile3d")  # 2.5 mm

    def torque_body(self, x: EffectInputs) -> torch.Tensor:
        r = self.tensor("offset", x.p).expand_as(x.p)
        thrust = torch.zeros_like(x.p)
        thrust[:, 2] = x.motor_thrust.sum(-1)
        return -torch.cross(r, thrust, dim=-1)

    @classmethod
    def fit_spec(cls, vehicle: FitVehicle) -> FitSpec:
        """x and y: a z offset makes no torque with the thrust along z."""
        return keyed(cls, (("offset", 0), ("offset", 1)), (1e-3, 1e-3), neutral={"offset": [0.0, 0.0, 0.0]})
