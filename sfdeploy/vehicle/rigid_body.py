"""The rigid body: the one home of Euler's equation J w_dot + w x (J w) = torque (body frame FLU) and of
the semi-implicit Euler step that integrates it.

Forward (:func:`angular_acceleration`, the simulator and the model check's open-loop prediction) and inverse
(:func:`euler_torque`, the torque a log's gyro shows, and the inertia fit's regressors); the step
(:func:`semi_implicit_euler`) is the simulator's and the open-loop prediction's. Vectors (rad/s,
rad/s^2, N m) hold their components along ``dim``: -1 for (..., 3) rows, 0 for the simulator's
component-major (3, B). The inertia (kg m^2) is a (3, 3) matrix for the whole batch, a (B, 3, 3) one per
batch element, or, in :func:`angular_acceleration` without ``inertia_inv``, the diagonal entries laid out
as the vectors are. Numpy callers convert at the call.
"""

from __future__ import annotations

import torch

from ..frames import quat_integrate


def angular_acceleration(torque: torch.Tensor, w: torch.Tensor, inertia: torch.Tensor,
                         inertia_inv: torch.Tensor | None = None, dim: int = -1) -> torch.Tensor:
    """w_dot = J^-1 (torque - w x J w), rad/s^2, of body ``torque`` (N m) at body rate ``w`` (rad/s).

    ``inertia_inv`` None: ``inertia`` is the diagonal of J, shaped like the vectors (or broadcasting to them);
    else J as a matrix and ``inertia_inv`` its inverse."""
    if inertia_inv is None:
        return (torque - torch.linalg.cross(w, inertia * w, dim=dim)) / inertia
    return _times(inertia_inv, torque - torch.linalg.cross(w, _times(inertia, w, dim), dim=dim), dim)


def euler_torque(w: torch.Tensor, w_dot: torch.Tensor, inertia: torch.Tensor, dim: int = -1) -> torch.Tensor:
    """J w_dot + w x J w (N m): the body torque that gives angular acceleration ``w_dot`` (rad/s^2) at body
    rate ``w`` (rad/s) for inertia matrix ``inertia`` (kg m^2; for the inertia fit, any 3x3 basis matrix)."""
    return _times(inertia, w_dot, dim) + torch.linalg.cross(w, _times(inertia, w, dim), dim=dim)


def semi_implicit_euler(p: torch.Tensor, v: torch.Tensor, q: torch.Tensor, w: torch.Tensor, accel: torch.Tensor,
                        w_dot: torch.Tensor, h: torch.Tensor, dim: int = -1) -> tuple[torch.Tensor, ...]:
    """One step of ``h`` s (a tensor: 0-d, or per row broadcasting to the vectors): velocity (m/s) by the
    world acceleration ``accel`` (m/s^2) and body rate (rad/s) by ``w_dot`` (rad/s^2) first, then position
    (m) with the new velocity and the attitude quaternion rotated by the new rate (exact exponential map).
    Returns (p, v, q, w)."""
    v = torch.addcmul(v, accel, h)
    p = torch.addcmul(p, v, h)
    w = torch.addcmul(w, w_dot, h)
    return p, v, quat_integrate(q, w, h, dim=dim), w


def _times(matrix: torch.Tensor, x: torch.Tensor, dim: int) -> torch.Tensor:
    """``matrix`` @ each vector of ``x`` (components along ``dim``); a (B, 3, 3) matrix acts per batch element."""
    if dim != 0:
        return x @ matrix.mT if matrix.dim() == 2 else (matrix @ x.unsqueeze(-1)).squeeze(-1)
    return matrix @ x if matrix.dim() == 2 else (matrix @ x.T.unsqueeze(-1)).squeeze(-1).T
