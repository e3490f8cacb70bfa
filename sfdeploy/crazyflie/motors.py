"""The Crazyflie firmware's motor order M1..M4 against a vehicle model's rotor order.

The firmware logs ``motor.m1..m4`` / ``rpm.m1..m4`` in its own order (M1 front-right,
M2 back-right, M3 back-left, M4 front-left: ``logs.usd.CRAZYFLIE_MOTOR_ANGLES_DEG``); flight
logs and the simulator use the vehicle file's rotor order (``rotor_angles_deg``). Rotors are
matched by their angle around the body and their spin (:func:`sfdeploy.vehicle.rotors.match_rotor_order`).
"""

from __future__ import annotations

from ..logs.usd import CRAZYFLIE_MOTOR_ANGLES_DEG, CRAZYFLIE_MOTOR_DIRECTIONS
from ..vehicle import VehicleModel
from ..vehicle.rotors import inverse_order, match_rotor_order


def firmware_to_vehicle_rotors(vehicle: VehicleModel) -> list[int]:
    """``order[j]`` = the vehicle rotor index of firmware motor M(j+1). Raises
    :class:`~sfdeploy.errors.InputError` if the vehicle's rotors do not sit and spin as the firmware's motors."""
    return inverse_order(match_rotor_order(CRAZYFLIE_MOTOR_ANGLES_DEG, vehicle.geometry, CRAZYFLIE_MOTOR_DIRECTIONS,
                                           what=f"the Crazyflie firmware's motors M1..M4 on vehicle {vehicle.name!r}"))
