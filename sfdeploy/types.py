"""Core types: the vehicle state and the CTBR command, both batched torch tensors.

A single vehicle is a batch of one. Frames and units follow :mod:`sfdeploy.frames`:
world ENU, body FLU, quaternion (w, x, y, z) body -> world, SI units.
"""

from collections.abc import Callable
from dataclasses import dataclass, fields, replace

import torch


@dataclass
class State:
    """Vehicle state, each field with a leading batch dimension B.

    p: (B, 3) position, world, m.        q: (B, 4) attitude, (w, x, y, z) body -> world.
    v: (B, 3) velocity, world, m/s.      w: (B, 3) body rates, FLU, rad/s.
    rotor_speed: (B, 4) rad/s or None.   vbat: (B,) battery voltage, V, or None.
    """

    p: torch.Tensor
    q: torch.Tensor
    v: torch.Tensor
    w: torch.Tensor
    rotor_speed: torch.Tensor | None = None
    vbat: torch.Tensor | None = None

    @property
    def batch_size(self) -> int:
        return self.p.shape[0]

    def map(self, fn: Callable[[torch.Tensor], torch.Tensor]) -> "State":
        """A new state with ``fn`` applied to every tensor field (None stays None)."""
        return replace(self, **{f.name: None if getattr(self, f.name) is None else fn(getattr(self, f.name))
                                for f in fields(self)})

    def clone(self) -> "State":
        return self.map(torch.clone)

    def to(self, device: torch.device | str) -> "State":
        return self.map(lambda x: x.to(device))

    def index(self, i: int | slice | torch.Tensor) -> "State":
        """The sub-batch ``i`` (keeps the batch dimension for an int)."""
        sel = slice(i, i + 1) if isinstance(i, int) else i
        return self.map(lambda x: x[sel])


@dataclass
class CTBR:
    """Collective thrust and body rates.

    thrust: (B,) collective thrust along body +z, N.
    rates: (B, 3) body-rate setpoint, FLU, rad/s.
    """

    thrust: torch.Tensor
    rates: torch.Tensor

    @property
    def batch_size(self) -> int:
        return self.thrust.shape[0]

    def is_finite(self) -> torch.Tensor:
        """(B,) True where every value is finite."""
        return torch.isfinite(self.thrust) & torch.isfinite(self.rates).all(dim=-1)

    def as_tensor(self) -> torch.Tensor:
        """(B, 4): thrust N, then rates rad/s."""
        return torch.cat((self.thrust.unsqueeze(-1), self.rates), dim=-1)

    @staticmethod
    def from_tensor(x: torch.Tensor) -> "CTBR":
        """Inverse of :meth:`as_tensor`."""
        return CTBR(thrust=x[..., 0], rates=x[..., 1:4])
