"""motor_asymmetry: motors and propellers differ, each motor's thrust scaled by its own factor."""

from __future__ import annotations

import numpy as np
import torch

from .base import Effect, EffectInputs, HiddenExample, Param, Plausible
from .fit import FitSpec, FitVehicle


class MotorAsymmetry(Effect):
    name = "motor_asymmetry"
    summary = "motors and propellers differ: each motor's thrust is scaled by its own factor"
    regime = "shows as a constant torque, largest at high thrust"
    params = {"scale": Param((1.0, 1.0, 1.0, 1.0), 0.5, 1.5, "", size=4, doc="per-motor thrust factor",
                             plausible=Plausible(0.8, 1.2))}
    # one weak motor (a chipped propeller): 6 % less thrust; less the patterns no log can tell from others
    # (the spin-direction pattern, and the uniform one that is k_f's, see fit_spec) the check reports
    # (1, 0.97, 1, 1.03) and k_f x 0.985
    example = HiddenExample({"scale": [1.0, 0.94, 1.0, 1.0]}, "agile3d")

    def thrust_scale(self, x: EffectInputs) -> torch.Tensor:
        return self.tensor("scale", x.motor_thrust).expand_as(x.motor_thrust)

    @classmethod
    def fit_spec(cls, vehicle: FitVehicle) -> FitSpec:
        """Per-motor thrust factors 1 + B u, B spanning the patterns that leave a trace and are not the
        thrust coefficient.

        Scaling thrust along the spin-direction pattern changes neither the collective thrust nor the
        roll/pitch torque of an X or + frame, and the yaw moment comes from k_m omega^2 (unscaled),
        so that pattern is not identifiable and is held at zero. Scaling every motor alike is a change
        of k_f, which every fit refits as a nuisance: the factors average 1.
        """
        d = np.asarray(vehicle.rotor_directions, dtype=float)
        n = len(d)
        held = np.stack((d / np.linalg.norm(d), np.full(n, 1.0 / np.sqrt(n))), axis=-1)
        basis = np.linalg.svd(np.eye(n) - held @ held.T)[0][:, :n - 2]  # orthonormal complement of both
        scale = 0.05

        def encode(values: dict) -> np.ndarray:
            return basis.T @ (np.asarray(values.get("scale", (1.0,) * 4), dtype=float) - 1.0) / scale

        def decode(u: np.ndarray, values: dict) -> dict:
            s = np.clip(1.0 + basis @ (np.asarray(u) * scale), 0.5, 1.5)
            return {**values, "scale": [float(x) for x in s]}

        return FitSpec(cls.name, tuple(f"scale[{i}]" for i in range(n)), ("",) * n, encode, decode,
                       lambda v: np.asarray(v["scale"], dtype=float), np.full(n - 2, -10.0), np.full(n - 2, 10.0),
                       {"scale": [1.0] * n}, variables_of=("scale",) * (n - 2))
