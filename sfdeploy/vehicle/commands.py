"""CTBR in N -> the firmware's command: the one place a collective thrust becomes a motor command.

Links (simulated, radio, PX4) and training call this with the calibration the
controller believes in, which may differ from the vehicle that really flies.
"""

import torch

from ..types import CTBR
from .model import VehicleModel


def collective_thrust_to_command(thrust: torch.Tensor, vehicle: VehicleModel, vbat: torch.Tensor | float) -> torch.Tensor:
    """Collective thrust (B,) in N -> motor command fraction (B,) in [0, 1] (= PWM / 65536).

    Each motor is asked for a quarter of the thrust through the vehicle's thrust
    map at battery voltage ``vbat`` (V); the body-rate controller then adds its
    differential terms around this common command.
    """
    n = len(vehicle.rotor_directions)
    return vehicle.thrust_map.command(thrust / n, vbat)


def command_to_collective_thrust(command: torch.Tensor, vehicle: VehicleModel, vbat: torch.Tensor | float) -> torch.Tensor:
    """Inverse of :func:`collective_thrust_to_command`: motor command fraction -> N."""
    return len(vehicle.rotor_directions) * vehicle.thrust_map.thrust(command, vbat)


def ctbr_to_firmware(cmd: CTBR, vehicle: VehicleModel, vbat: torch.Tensor | float) -> tuple[torch.Tensor, torch.Tensor]:
    """A CTBR command -> (collective command fraction (B,), body-rate setpoint (B, 3) rad/s FLU)."""
    return collective_thrust_to_command(cmd.thrust, vehicle, vbat), cmd.rates
