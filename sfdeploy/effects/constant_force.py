"""constant_force: a constant external force in the world frame."""

from __future__ import annotations

import torch

from .base import Effect, EffectInputs, HiddenExample, Param, Plausible
from .fit import FitSpec, FitVehicle, keyed


class ConstantForce(Effect):
    name = "constant_force"
    summary = "a constant external force (a tether, a draught, a mis-estimated mass)"
    regime = "everywhere, independent of the state"
    params = {"force": Param((0.0, 0.0, 0.0), -100.0, 100.0, "N", size=3, doc="force in the world frame",
                             plausible=Plausible(-0.3, 0.3, "weight", "a fraction of the weight"))}
    example = HiddenExample({"force": [0.004, -0.003, 0.002]}, "agile3d")  # a draught

    def force_world(self, x: EffectInputs) -> torch.Tensor:
        return self.tensor("force", x.p).expand_as(x.p)

    @classmethod
    def fit_spec(cls, vehicle: FitVehicle) -> FitSpec:
        return keyed(cls, (("force", 0), ("force", 1), ("force", 2)), (1e-3,) * 3,
                     neutral={"force": [0.0, 0.0, 0.0]})
