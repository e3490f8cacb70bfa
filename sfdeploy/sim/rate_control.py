"""Onboard body-rate controllers and the mixer, batched and functional (state in, state out).

``CrazyflieRatePID`` is the Crazyflie firmware ``pid_rate`` controller as the
SimpleFlight simulator runs it (reference/SIMPLEFLIGHT.md): gains act on deg/s,
D on the measurement -(w - w_prev)/dt, integral clipped to +-i_limit (deg),
outputs clipped to +-output_limit PWM units, then the quadrotor mixer. The
arithmetic is done in rad/s with the gains converted once (identical result).
The mixer is built from the rotor geometry:
m_i = T + sign(y_i) r - sign(x_i) p - dir_i y with r = out_x/2, p = out_y/2,
y = out_z; that is SimpleFlight's mixer for its rotor order and the firmware's
legacy mixer for the firmware's motor order.
"""

from typing import Protocol

import torch

from ..units import PWM_FULL_SCALE, deg_to_rad, rad_to_deg
from ..vehicle import VehicleModel


def mixer_matrix(vehicle: VehicleModel, dtype: torch.dtype = torch.float32) -> torch.Tensor:
    """(3, 4) map from (out_x, out_y, out_z) in PWM units to per-motor PWM offsets."""
    pos = vehicle.rotor_positions(torch.float64)
    dirs = torch.tensor(vehicle.rotor_directions, dtype=torch.float64)
    m = torch.stack((torch.sign(pos[:, 1]) / 2, -torch.sign(pos[:, 0]) / 2, -dirs), dim=0)
    return m.to(dtype)


class RateController(Protocol):
    """What the simulator needs from an onboard rate controller (functional; state is a tuple of tensors
    with the batch as leading dimension, updated in place only by the two reset methods)."""

    def initial_state(self, batch: int, device: torch.device, dtype: torch.dtype) -> tuple[torch.Tensor, ...]:
        """Controller state for ``batch`` envs at rest."""
        ...

    def __call__(self, state: tuple[torch.Tensor, ...], thrust_cmd: torch.Tensor, rate_sp: torch.Tensor,
                 rate: torch.Tensor, dt: float) -> tuple[torch.Tensor, tuple[torch.Tensor, ...]]:
        """thrust_cmd (B,) command fraction; rate_sp, rate (B, 3) rad/s FLU; dt s -> (motor commands (B, 4)
        in [0, 1], new state)."""
        ...

    def reset_state(self, state: tuple[torch.Tensor, ...], sel, rate: torch.Tensor | None) -> None:
        """Reset envs ``sel`` (index or slice) in place; ``rate`` (n, 3) rad/s is their current body rate
        (the D-term memory), None for zero."""
        ...

    def zero_integral(self, state: tuple[torch.Tensor, ...], sel) -> None:
        """Zero the integral terms of envs ``sel`` in place (the firmware does this whenever thrust is 0)."""
        ...


class CrazyflieRatePID:
    """Firmware rate PID + mixer. State: (integral (B, 3) rad, previous rate (B, 3) rad/s)."""

    def __init__(self, vehicle: VehicleModel, device: torch.device, dtype: torch.dtype):
        cfg = vehicle.rate_controller
        kw = {"device": device, "dtype": dtype}
        to_out = rad_to_deg(1.0)  # the firmware gains act on degrees
        self.kp = torch.tensor(cfg.kp, **kw) * to_out
        self.ki = torch.tensor(cfg.ki, **kw) * to_out
        self.kd = torch.tensor(cfg.kd, **kw) * to_out
        self.i_limit = deg_to_rad(torch.tensor(cfg.i_limit, **kw))
        self.output_limit = cfg.output_limit
        self.mix = (mixer_matrix(vehicle, dtype) / PWM_FULL_SCALE).to(device)

    def initial_state(self, batch: int, device: torch.device, dtype: torch.dtype) -> tuple[torch.Tensor, torch.Tensor]:
        z = torch.zeros(batch, 3, device=device, dtype=dtype)
        return z, z.clone()

    def __call__(self, state: tuple[torch.Tensor, torch.Tensor], thrust_cmd: torch.Tensor, rate_sp: torch.Tensor,
                 rate: torch.Tensor, dt: float) -> tuple[torch.Tensor, tuple[torch.Tensor, torch.Tensor]]:
        """thrust_cmd (B,) command fraction; rate_sp, rate (B, 3) rad/s -> (motor commands (B, 4) in [0, 1], state)."""
        integral, prev = state
        error = rate_sp - rate
        integral = torch.maximum(torch.minimum(integral + error * dt, self.i_limit), -self.i_limit)
        out = self.kp * error + self.ki * integral - self.kd * ((rate - prev) / dt)
        out = out.clamp(-self.output_limit, self.output_limit)
        motors = (thrust_cmd.unsqueeze(-1) + out @ self.mix).clamp(0.0, 1.0)
        return motors, (integral, rate)

    def reset_state(self, state: tuple[torch.Tensor, torch.Tensor], sel, rate: torch.Tensor | None) -> None:
        integral, prev = state
        integral[sel] = 0.0
        prev[sel] = 0.0 if rate is None else rate

    def zero_integral(self, state: tuple[torch.Tensor, torch.Tensor], sel) -> None:
        state[0][sel] = 0.0


def make_rate_controller(vehicle: VehicleModel, device: torch.device, dtype: torch.dtype) -> RateController:
    """The rate controller named by ``vehicle.rate_controller.kind``."""
    kind = vehicle.rate_controller.kind
    if kind == "crazyflie_pid":
        return CrazyflieRatePID(vehicle, device, dtype)
    raise NotImplementedError(f"rate controller {kind!r} is not available in the simulator yet")
