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
from ..validation import mapping, number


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
    def from_dict(d: object, field: str = "action") -> "ActionScaling":
        """Parse and validate the metadata form: full scale 1e-4..1e4 N, max rate 1e-3..100 rad/s, clip 1e-3..1."""
        d = mapping(d, field)
        p = field + "."
        return ActionScaling(thrust_full_scale=number(d, "thrust_full_scale", 1e-4, 1e4, "N", p),
                             max_rate=number(d, "max_rate", 1e-3, 100.0, "rad/s", p),
                             thrust_clip=number(d, "thrust_clip", 1e-3, 1.0, "", p))
