"""Rotor geometry and the rotor wrench: the one home of rotor speeds -> body force and torque.

Rotor i sits at ``arm_length`` from the centre at ``angles_deg[i]`` from body x (counter-clockwise seen
from above, body frame FLU) and spins ``directions[i]`` about body +z (+1 counter-clockwise seen from
above). Rotor i makes the thrust f_i = k_f omega_i^2 (N) along body +z at its hub and the drag moment
-directions[i] k_m omega_i^2 (N m) about body z, so the body wrench is

    torque = (sum y_i f_i, -sum x_i f_i, -sum dir_i k_m omega_i^2),  force = (0, 0, sum f_i).

The simulator (a batch of vehicles), the model-check replay (a batch of log samples), system
identification (free k_f, k_m/k_f) and the rate controllers' mixers all take these matrices from here.
Matrices map per-rotor columns: tensors are rotor-major, (4, B), the component-major layout of the
simulator; a (B, 4) caller passes its transpose.

Logs number their motors their own way (the Crazyflie firmware's M1..M4): :func:`match_rotor_order`
matches them to the vehicle's rotors by angle, with one tolerance, and refuses what does not match.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import torch

from ..errors import InputError
from ..units import deg_to_rad, wrap_degrees

MATCH_TOLERANCE_DEG = 10.0
"""Two motors are the same rotor when their angles around the body differ by at most this (deg). Rotors of
a quadrotor are 90 deg apart, so the match is unambiguous; 10 deg lets a vehicle file hold measured angles
of a slightly irregular frame."""


@dataclass(frozen=True)
class RotorGeometry:
    """Where the rotors sit and how they spin: ``angles_deg`` (deg), ``directions`` (+1 CCW from above),
    ``arm_length`` (m) and the drag-moment coefficient ``k_m`` (N m/(rad/s)^2)."""

    angles_deg: tuple[float, ...]
    directions: tuple[int, ...]
    arm_length: float
    k_m: float

    @staticmethod
    def of(vehicle) -> "RotorGeometry":
        """The geometry of a :class:`~sfdeploy.vehicle.VehicleModel`."""
        return RotorGeometry(tuple(vehicle.rotor_angles_deg), tuple(vehicle.rotor_directions),
                             vehicle.arm_length, vehicle.k_m)

    def permuted(self, order: Sequence[int]) -> "RotorGeometry":
        """The same rotors numbered ``order``: rotor j of the result is rotor ``order[j]`` of this one."""
        return RotorGeometry(tuple(self.angles_deg[i] for i in order), tuple(self.directions[i] for i in order),
                             self.arm_length, self.k_m)

    def positions(self, dtype: torch.dtype = torch.float32) -> torch.Tensor:
        """(4, 3) rotor hub positions in the body frame FLU, m."""
        a = deg_to_rad(torch.tensor(self.angles_deg, dtype=torch.float64))
        pos = torch.stack((torch.cos(a), torch.sin(a), torch.zeros_like(a)), dim=-1) * self.arm_length
        return pos.to(dtype)

    def thrust_to_torque(self, dtype: torch.dtype = torch.float64) -> torch.Tensor:
        """(3, 4): per-rotor thrust (N) -> body torque of the thrusts about the centre (y_i, -x_i, 0), N m."""
        pos = self.positions(torch.float64)
        return torch.stack((pos[:, 1], -pos[:, 0], torch.zeros(4, dtype=torch.float64))).to(dtype)

    def drag_to_torque(self, dtype: torch.dtype = torch.float64) -> torch.Tensor:
        """(3, 4): per-rotor omega^2 ((rad/s)^2) -> body drag moment (0, 0, -dir_i k_m), N m."""
        zeros = torch.zeros(4, dtype=torch.float64)
        return torch.stack((zeros, zeros, -self.k_m * torch.tensor(self.directions, dtype=torch.float64))).to(dtype)

    def effectiveness(self, k_f: float, dtype: torch.dtype = torch.float64) -> torch.Tensor:
        """(4, 4): per-rotor thrust (N) -> (torque x, y, z (N m), collective thrust (N)), with the drag moment
        written per newton of thrust (-dir_i k_m / k_f, m) for rotor thrust coefficient ``k_f``."""
        torque = self.thrust_to_torque(torch.float64)
        torque[2] = -torch.tensor(self.directions, dtype=torch.float64) * (self.k_m / k_f)
        return torch.cat((torque, torch.ones(1, 4, dtype=torch.float64))).to(dtype)


def rotor_thrust(rotor_speed: torch.Tensor, k_f: torch.Tensor | float) -> tuple[torch.Tensor, torch.Tensor]:
    """(omega^2 ((rad/s)^2), thrust k_f omega^2 (N)) per rotor of rotor speeds in rad/s (any layout;
    ``k_f`` N/(rad/s)^2 broadcasts)."""
    omega2 = rotor_speed * rotor_speed
    return omega2, k_f * omega2


class RotorWrench:
    """The body wrench of the rotors of one geometry, for tensors of one dtype and device.

    :meth:`__call__` takes rotor-major (4, B) per-rotor thrust and omega^2 and returns (3, B) torque and
    force; a batch of one vehicle is B = 1, a log is B = its samples.
    """

    def __init__(self, geometry: RotorGeometry, dtype: torch.dtype = torch.float64,
                 device: str | torch.device = "cpu"):
        self.geometry = geometry
        zeros = torch.zeros(3, 4, dtype=dtype)
        force = torch.cat((torch.zeros(2, 4, dtype=dtype), torch.ones(1, 4, dtype=dtype)))
        # (6, 4): rows torque x, y, z then force x, y, z
        self.thrust_to_wrench = torch.cat((geometry.thrust_to_torque(dtype), force)).to(device)
        self.drag_to_wrench = torch.cat((geometry.drag_to_torque(dtype), zeros)).to(device)

    def __call__(self, thrust: torch.Tensor, omega2: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Body torque (3, B) N m and force (3, B) N (FLU) of per-rotor thrust (4, B) N (after any effect
        has scaled it) and omega^2 (4, B) (rad/s)^2 (whose drag moment makes the yaw torque)."""
        return torch.addmm(self.drag_to_wrench @ omega2, self.thrust_to_wrench, thrust).split_with_sizes((3, 3))


def match_rotor_order(angles_deg: Sequence[float] | None, geometry: RotorGeometry,
                      directions: Sequence[int] | None = None, what: str = "the log") -> list[int]:
    """For each rotor i of ``geometry``, the index ``order[i]`` of the motor in ``angles_deg`` (deg around
    the body, as :class:`RotorGeometry`) that sits at the same angle, within :data:`MATCH_TOLERANCE_DEG`;
    ``angles_deg`` None: the motors are numbered as the rotors (our own logs), the identity.

    ``directions`` (+1/-1 per motor, optional) must then spin as the matched rotors do. Raises
    :class:`~sfdeploy.errors.InputError` naming ``what`` and both layouts when the motors do not match
    the rotors one to one.
    """
    if angles_deg is None:
        return list(range(len(geometry.angles_deg)))
    angles = [float(a) for a in angles_deg]
    order = []
    for a in geometry.angles_deg:
        match = [j for j, b in enumerate(angles) if abs(wrap_degrees(a - b)) <= MATCH_TOLERANCE_DEG]
        if len(match) != 1 or match[0] in order:
            raise InputError(f"{what}: its motors sit at {list(angles_deg)} deg, the vehicle's rotors at "
                             f"{list(geometry.angles_deg)} deg: no one-to-one match within "
                             f"{MATCH_TOLERANCE_DEG:g} deg")
        order.append(match[0])
    if len(angles) != len(order):
        raise InputError(f"{what}: {len(angles)} motors for the vehicle's {len(order)} rotors")
    if directions is not None and [int(directions[j]) for j in order] != list(geometry.directions):
        raise InputError(f"{what}: its motors spin {list(directions)}, the vehicle's rotors at the "
                         f"same angles spin {list(geometry.directions)}")
    return order


def inverse_order(order: Sequence[int]) -> list[int]:
    """The inverse permutation: ``inverse_order(order)[order[i]] == i``."""
    inv = [0] * len(order)
    for i, j in enumerate(order):
        inv[j] = i
    return inv
