"""The Crazyflie firmware's motor order M1..M4 against a vehicle model's rotor order.

The firmware logs ``motor.m1..m4`` / ``rpm.m1..m4`` in its own order (M1 front-right,
M2 back-right, M3 back-left, M4 front-left: ``logs.usd.CRAZYFLIE_MOTOR_ANGLES_DEG``); flight
logs and the simulator use the vehicle file's rotor order (``rotor_angles_deg``). Rotors are
matched by their angle around the body.
"""

from __future__ import annotations

import math

from ..logs.usd import CRAZYFLIE_MOTOR_ANGLES_DEG
from ..vehicle import VehicleModel

MATCH_TOLERANCE_DEG = 10.0


def firmware_to_vehicle_rotors(vehicle: VehicleModel) -> list[int]:
    """``order[j]`` = the vehicle rotor index of firmware motor M(j+1); identity if the layouts do not match."""
    order = []
    for fw_angle in CRAZYFLIE_MOTOR_ANGLES_DEG:
        gaps = [abs(math.remainder(a - fw_angle, 360.0)) for a in vehicle.rotor_angles_deg]
        best = min(range(len(gaps)), key=gaps.__getitem__)
        if gaps[best] > MATCH_TOLERANCE_DEG or best in order:
            return list(range(len(CRAZYFLIE_MOTOR_ANGLES_DEG)))
        order.append(best)
    return order
