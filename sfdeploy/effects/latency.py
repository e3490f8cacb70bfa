"""latency: the command reaches the motors late."""

from __future__ import annotations

import numpy as np

from .base import Effect, HiddenExample, Param, Plausible
from .fit import FitSpec, FitVehicle, keyed


class Latency(Effect):
    name = "latency"
    summary = "the command reaches the motors late (radio, firmware queues): a pure delay"
    regime = "shows in fast manoeuvres"
    params = {"delay": Param(0.01, 0.0, 0.5, "s", doc="rounded to whole control periods",
                             plausible=Plausible(0.0, 0.15))}
    example = HiddenExample({"delay": 0.03}, "agile3d", "motors")  # 30 ms command delay

    def command_delay(self) -> float:
        return self.delay

    @classmethod
    def fit_spec(cls, vehicle: FitVehicle) -> FitSpec:
        """Fitted from the motor commands only (measured rotor speeds already carry the delay)."""
        return keyed(cls, (("delay", None),), (0.01,), neutral={"delay": 0.0},
                     grid=tuple(np.array([d]) for d in (0.01, 0.02, 0.04, 0.06, 0.1)), needs_motors=True)
