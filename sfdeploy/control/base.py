"""The controller interface: state + reference -> CTBR command."""

from typing import Protocol

import torch

from ..trajectories import Trajectory
from ..types import CTBR, State


class Controller(Protocol):
    """Maps the (batched) vehicle state and a reference trajectory at time ``t`` (B,) s to CTBR."""

    name: str
    control_period: float  # s

    def reset(self, batch_size: int) -> None:
        """Forget any internal state (a new flight)."""

    def act(self, state: State, traj: Trajectory, t: torch.Tensor) -> CTBR:
        """The command for this control period."""
