"""Collective thrust in N <-> PX4's normalised thrust: the one place this mapping lives.

PX4 takes the collective thrust of SET_ATTITUDE_TARGET as a normalised t in [0, 1]. Its control
allocator spreads t and the torque over the motors as relative thrust, and its output stage turns
relative thrust into motor output c through the thrust curve rel = F c^2 + (1 - F) c with
F = THR_MDL_FAC. When THR_MDL_FAC matches the motors (the vehicle's ``px4_curve`` thrust map), t is
linear in thrust: T = t * T_max, T_max the collective thrust at full output, and the hover thrust
(MPC_THR_HOVER) is m g / T_max. If PX4 runs another THR_MDL_FAC, the mapping below follows the
real motor curve through PX4's inverse curve exactly.

When PX4's THR_MDL_FAC is the motors' curve factor, t is the relative thrust itself and is computed
as that, T / T_max (the inverse curve and PX4's forward curve would cancel); otherwise the motor
output c comes from the vehicle's thrust map and t = PX4's curve at c.

Battery: T_max sags with the battery (the ``px4_curve`` law k V^e; for the Air 76.2 N at 15.2 V but
66.3 N at 14.0 V) while PX4 passes t straight through unless MC_BAT_SCALE_EN is set. The flight
mapping therefore takes the measured battery voltage (compensating in the adapter; leave
MC_BAT_SCALE_EN off then), checked by :func:`sfdeploy.vehicle.battery.check_battery` as the Crazyflie
path does: a missing or implausible reading is refused, never replaced by the nominal voltage. The
planning values (``max_thrust``, ``hover_thrust``, ``px4_params``) are at the nominal voltage unless
one is given. On a real vehicle t = 0 is motor idle, not zero thrust.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch

from ..errors import InputError
from ..validation import integer, mapping, number
from ..vehicle import ThrustMap, VehicleModel
from ..vehicle.thrust_map import px4_thrust_curve, px4_thrust_curve_inverse


@dataclass(frozen=True)
class Px4Thrust:
    """The mapping for one vehicle: its per-motor thrust map (N of motor output c and battery V), motor
    count, the THR_MDL_FAC set on PX4, the nominal battery voltage (V) and the weight (N)."""

    motor_map: ThrustMap
    n_motors: int
    thr_mdl_fac: float
    battery_nominal: float
    weight: float

    @property
    def linear(self) -> bool:
        """PX4's THR_MDL_FAC is the motors' own curve factor: t is linear in thrust, t = T / T_max."""
        return self.motor_map.kind == "px4_curve" and self.motor_map.coeffs[2] == self.thr_mdl_fac

    def _motor_full_thrust(self, vbat: float) -> torch.Tensor:
        """Thrust of one motor at full output (c = 1, where PX4's curve is 1 too), N."""
        return self.motor_map.thrust(torch.tensor(1.0, dtype=torch.float64), vbat)

    def to_normalized(self, thrust: torch.Tensor, vbat: float) -> torch.Tensor:
        """Collective thrust (N) -> PX4 normalised thrust t in [0, 1] at battery ``vbat`` V."""
        per_motor = torch.as_tensor(thrust, dtype=torch.float64) / self.n_motors
        if self.linear:
            return (per_motor / self._motor_full_thrust(vbat)).clamp(0.0, 1.0)
        c = self.motor_map.command(per_motor, vbat)
        return px4_thrust_curve(c, self.thr_mdl_fac).clamp(0.0, 1.0)

    def to_newtons(self, t: torch.Tensor, vbat: float) -> torch.Tensor:
        """PX4 normalised thrust t -> collective thrust in N at battery ``vbat`` V."""
        t = torch.as_tensor(t, dtype=torch.float64)
        if self.linear:
            return self.n_motors * t.clamp(0.0, 1.0) * self._motor_full_thrust(vbat)
        return self.n_motors * self.motor_map.thrust(px4_thrust_curve_inverse(t, self.thr_mdl_fac), vbat)

    def max_thrust(self, vbat: float | None = None) -> float:
        """Collective thrust at t = 1, N, at battery ``vbat`` V (None: the nominal voltage)."""
        v = self.battery_nominal if vbat is None else vbat
        return float(self.to_newtons(torch.tensor(1.0, dtype=torch.float64), v))

    def hover_thrust(self, vbat: float | None = None) -> float:
        """Normalised thrust that carries the weight (PX4's MPC_THR_HOVER) at battery ``vbat`` V (None: the
        nominal voltage)."""
        v = self.battery_nominal if vbat is None else vbat
        return float(self.to_normalized(torch.tensor(self.weight, dtype=torch.float64), v))

    def px4_params(self) -> dict[str, float]:
        """The PX4 parameters this mapping assumes (set them on the vehicle)."""
        return {"THR_MDL_FAC": self.thr_mdl_fac, "MPC_THR_HOVER": round(self.hover_thrust(), 4), "MC_BAT_SCALE_EN": 0}

    def to_dict(self) -> dict:
        """The YAML form (``px4_thrust.yaml`` in a bundle), with derived values for people."""
        return {
            "motor_map": self.motor_map.to_dict(), "n_motors": self.n_motors, "thr_mdl_fac": self.thr_mdl_fac,
            "battery_nominal": self.battery_nominal, "weight": self.weight,
            "derived": {"max_thrust_N": round(self.max_thrust(), 4), "hover_thrust": round(self.hover_thrust(), 4),
                        "px4_params": self.px4_params()},
        }

    @staticmethod
    def from_dict(d: object, field: str = "px4_thrust") -> "Px4Thrust":
        d = mapping(d, field)
        p = f"{field}."
        if "motor_map" not in d:
            raise InputError(f"{p}motor_map: missing or malformed field")
        return Px4Thrust(ThrustMap.from_dict(d["motor_map"], 0.0, field=f"{p}motor_map"),
                         integer(d, "n_motors", 1, 16, p), number(d, "thr_mdl_fac", 0.0, 1.0, "", p),
                         number(d, "battery_nominal", 0.5, 60.0, "V", p), number(d, "weight", 1e-3, 1e4, "N", p))


def px4_thrust_for(vehicle: VehicleModel, thr_mdl_fac: float | None = None) -> Px4Thrust:
    """The mapping of ``vehicle``; THR_MDL_FAC defaults to the vehicle's ``px4_curve`` factor (else PX4's 0)."""
    tm = vehicle.thrust_map
    if thr_mdl_fac is None:
        thr_mdl_fac = tm.coeffs[2] if tm.kind == "px4_curve" else 0.0
    return Px4Thrust(tm, len(vehicle.rotor_directions), float(thr_mdl_fac), vehicle.battery_nominal, vehicle.weight)
