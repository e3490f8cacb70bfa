"""A learned policy as a controller: observation -> network -> action scaling -> CTBR."""

import torch

from ..policy.export import LoadedPolicy
from ..policy.observation import observe
from ..trajectories import Trajectory
from ..types import CTBR, State


class PolicyController:
    """Runs a loaded policy (TorchScript or eager) under its own metadata."""

    def __init__(self, policy: LoadedPolicy):
        self.policy = policy
        self.meta = policy.metadata
        self.name = self.meta.name
        self.control_period = self.meta.control_period
        self.device = next(policy.module.parameters()).device

    def reset(self, batch_size: int) -> None:
        """The SimpleFlight actor is stateless."""

    @torch.inference_mode()
    def act(self, state: State, traj: Trajectory, t: torch.Tensor) -> CTBR:
        obs = observe(self.meta.observation, state.to(self.device), traj, t.to(self.device))
        return self.meta.action.to_ctbr(self.policy.module(obs))
