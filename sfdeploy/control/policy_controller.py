"""A learned policy as a controller: observation -> network -> action scaling -> CTBR."""

import warnings

import torch

from ..policy.export import LoadedPolicy
from ..policy.observation import observe
from ..trajectories import Trajectory
from ..types import CTBR, State

WARM_UP_CALLS = 3  # TorchScript's profiling executor has optimised the graph after two runs


class PolicyController:
    """Runs a loaded policy (TorchScript or eager) under its own metadata.

    A TorchScript actor is frozen (weights become constants of the graph) for inference: the same
    arithmetic with less interpreter work per call, which matters at a batch of one.
    """

    def __init__(self, policy: LoadedPolicy):
        self.policy = policy
        self.meta = policy.metadata
        self.name = self.meta.name
        self.control_period = self.meta.control_period
        self.device = next(policy.module.parameters()).device
        self.module = _frozen(policy.module)

    @torch.inference_mode()
    def reset(self, batch_size: int) -> None:
        """The SimpleFlight actor is stateless; this warms the network up instead.

        TorchScript's profiling executor optimises a graph on its first calls (tens of ms at a
        batch of one): those calls happen here, before a flight loop starts its clock.
        """
        obs = torch.zeros(batch_size, self.meta.observation.dim, device=self.device)
        for _ in range(WARM_UP_CALLS):
            self.module(obs)

    @torch.inference_mode()
    def act(self, state: State, traj: Trajectory, t: torch.Tensor) -> CTBR:
        if state.p.device != self.device:
            state, t = state.to(self.device), t.to(self.device)
        obs = observe(self.meta.observation, state, traj, t)
        return self.meta.action.to_ctbr(self.module(obs))


def _frozen(module: torch.nn.Module) -> torch.nn.Module:
    """``torch.jit.freeze`` of a TorchScript module (eval mode); other modules as they are."""
    if not isinstance(module, torch.jit.ScriptModule):
        return module
    with warnings.catch_warnings():  # TorchScript is deprecated in torch 2.10+, but it is what deployment uses
        warnings.simplefilter("ignore", DeprecationWarning)
        return torch.jit.freeze(module.eval())
