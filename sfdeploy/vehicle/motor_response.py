"""Motor response: the one home of motor command -> rotor speed (thrust map, then a first-order lag).

A motor commanded ``c`` (fraction 0..1) at battery ``vbat`` (V) settles at the rotor speed whose thrust the
thrust map gives, omega_ss = sqrt(thrust_map(c, vbat) / k_f) (rad/s). The rotor follows it with a discrete
first-order lag, one update per step of ``dt`` s (SimpleFlight's motor model):

    omega_k = omega_{k-1} + alpha (omega_ss,k - omega_{k-1}),  alpha = min(1, dt / tau),

with tau the spin-up time constant while omega_ss >= omega, the spin-down one otherwise. The simulator
steps it per rate-controller tick over a batch of vehicles (:func:`lag_step`); the model-check replay runs
it along a log's samples (:func:`lag_response`). Tensors are torch; numpy callers convert at the call.
"""

from __future__ import annotations

import math

import torch

from .thrust_map import ThrustMap


def lag_factor(dt: float, tau: torch.Tensor | float) -> torch.Tensor | float:
    """alpha = min(1, dt / tau) of a step of ``dt`` s for time constant(s) ``tau`` s (a float or a tensor)."""
    alpha = dt / tau
    return alpha.clamp(max=1.0) if isinstance(alpha, torch.Tensor) else min(1.0, alpha)


def steady_rotor_speed(thrust_map: ThrustMap, command: torch.Tensor, vbat: torch.Tensor | float,
                       inv_k_f: torch.Tensor | float) -> torch.Tensor:
    """Rotor speed (rad/s) at which a motor at ``command`` (fraction) and ``vbat`` (V) settles:
    sqrt(thrust (N) x ``inv_k_f`` ((rad/s)^2/N, 1 / k_f))."""
    return torch.sqrt(thrust_map.thrust(command, vbat) * inv_k_f)


def lag_step(rotor: torch.Tensor, target: torch.Tensor, alpha_up: torch.Tensor | float,
             alpha_down: torch.Tensor | float | None = None) -> torch.Tensor:
    """One lag update of rotor speeds towards ``target`` (same units); ``alpha_down`` (None: as up) applies
    where the target is below the current speed."""
    alpha = alpha_up if alpha_down is None else torch.where(target >= rotor, alpha_up, alpha_down).to(rotor.dtype)
    return torch.lerp(rotor, target, alpha)


def lag_response(target: torch.Tensor, alpha_up: float, alpha_down: float | None = None) -> torch.Tensor:
    """The lag along dim 0 of a sequence of targets (N, ...), starting at rest at ``target[0]``: row k is
    the speed after the update with target k.

    With one time constant this is the convolution with the lag's impulse response alpha (1 - alpha)^j
    (evaluated by FFT, cut where it has decayed below 1e-16); with two, the updates one by one."""
    if alpha_down is not None and alpha_down != alpha_up:
        rows = [target[0]]
        for k in range(1, len(target)):
            rows.append(lag_step(rows[-1], target[k], alpha_up, alpha_down))
        return torch.stack(rows)
    if alpha_up >= 1.0:
        return target.clone()
    taps = int(math.ceil(math.log(1e-16) / math.log(1.0 - alpha_up)))
    n = len(target)
    padded = torch.cat((target[:1].expand(taps, *target.shape[1:]), target))  # at rest before the start
    h = alpha_up * (1.0 - alpha_up) ** torch.arange(taps + 1, dtype=target.dtype)
    size = 1 << int(math.ceil(math.log2(taps + n + taps + 1)))
    h_f = torch.fft.rfft(h, size).reshape(-1, *([1] * (target.dim() - 1)))
    y = torch.fft.irfft(torch.fft.rfft(padded, size, dim=0) * h_f, size, dim=0)
    return y[taps:taps + n]
