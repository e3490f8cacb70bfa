"""Action scaling: the policy's [-1, 1]^4 action -> CTBR (N, rad/s). Recorded in the policy metadata.

SimpleFlight: body rates = a[0:3] * 180 deg/s (FLU); thrust command =
clamp((a[3] + 1) / 2, 0, 0.9) of full scale, where full scale is the training
vehicle's collective thrust at full motor command (4 KF = 0.504 N). In N that is
thrust = clamp((a3 + 1) / 2, 0, thrust_clip) * thrust_full_scale.
"""

import math
from dataclasses import asdict, dataclass

import torch

from ..types import CTBR


@dataclass(frozen=True)
class ActionScaling:
    """max_rate: rad/s per unit action; thrust_full_scale: N at (a3 + 1)/2 = 1; thrust_clip: upper clamp."""

    thrust_full_scale: float
    max_rate: float = math.pi
    thrust_clip: float = 0.9

    def to_ctbr(self, action: torch.Tensor) -> CTBR:
        """(B, 4) action -> CTBR."""
        frac = ((action[:, 3] + 1.0) / 2.0).clamp(0.0, self.thrust_clip)
        return CTBR(thrust=frac * self.thrust_full_scale, rates=action[:, :3] * self.max_rate)

    def from_ctbr(self, cmd: CTBR) -> torch.Tensor:
        """CTBR -> (B, 4) action (inverse of :meth:`to_ctbr` inside the clamp range)."""
        a3 = 2.0 * cmd.thrust / self.thrust_full_scale - 1.0
        return torch.cat((cmd.rates / self.max_rate, a3.unsqueeze(-1)), dim=-1)

    def to_dict(self) -> dict:
        return asdict(self)

    @staticmethod
    def from_dict(d: dict) -> "ActionScaling":
        return ActionScaling(**{k: float(d[k]) for k in ("thrust_full_scale", "max_rate", "thrust_clip")})
