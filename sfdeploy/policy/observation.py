"""The policy observation: the one place its layout is defined (shared by training and flight).

SimpleFlight layout (42 values, world frame, SI units):
1. ``rpos``: reference minus current position at ``future_points`` times
   t + i * ``future_spacing`` (i = 0..9, 0 to 0.45 s ahead), point-major -> 30;
2. ``vel``: world-frame linear velocity -> 3;
3. ``rotmat``: the body x, y and z axes in the world frame (the columns of
   R_world_from_body, one after the other) -> 9; or ``quat`` (w, x, y, z) -> 4.
The critic additionally sees t / episode_length repeated 4 times. With ``time_repeat`` > 0
(the time-input ablation) the actor sees it too: t / ``episode_time`` repeated ``time_repeat``
times, appended last, where t is the trajectory time.
"""

import functools
from dataclasses import asdict, dataclass

import torch

from ..frames import quat_body_axes
from ..trajectories import Trajectory
from ..types import State


@dataclass(frozen=True)
class ObservationSpec:
    """What the actor sees; ``attitude`` is ``rotmat`` (SimpleFlight) or ``quat`` (ablation)."""

    future_points: int = 10
    future_spacing: float = 0.05  # s
    attitude: str = "rotmat"
    time_repeat: int = 0  # > 0: the actor also sees t / episode_time this many times (ablation)
    episode_time: float = 10.0  # s, the training episode length the time input is relative to

    @property
    def dim(self) -> int:
        return 3 * self.future_points + 3 + (9 if self.attitude == "rotmat" else 4) + self.time_repeat

    def layout(self) -> list[dict]:
        """Named slices of the observation vector, for the metadata."""
        att = {"rotmat": "body x, y, z axes in world (columns of R_world_from_body)", "quat": "q (w, x, y, z) body->world"}
        return [
            {"name": "rpos", "size": 3 * self.future_points, "frame": "world", "unit": "m",
             "doc": f"p_ref(t + i*{self.future_spacing}s) - p, i = 0..{self.future_points - 1}, point-major"},
            {"name": "vel", "size": 3, "frame": "world", "unit": "m/s", "doc": "linear velocity"},
            {"name": self.attitude, "size": 9 if self.attitude == "rotmat" else 4, "frame": "world", "unit": "",
             "doc": att[self.attitude]},
        ] + ([{"name": "time", "size": self.time_repeat, "frame": "", "unit": "",
               "doc": f"t / {self.episode_time} s (trajectory time over the training episode length), repeated"}]
             if self.time_repeat else [])

    def to_dict(self) -> dict:
        return {**asdict(self), "dim": self.dim, "layout": self.layout()}

    @staticmethod
    def from_dict(d: dict) -> "ObservationSpec":
        return ObservationSpec(future_points=int(d["future_points"]), future_spacing=float(d["future_spacing"]),
                               attitude=str(d["attitude"]), time_repeat=int(d.get("time_repeat", 0)),
                               episode_time=float(d.get("episode_time", 10.0)))


def future_times(spec: ObservationSpec, t: torch.Tensor) -> torch.Tensor:
    """(B, K) times at which the reference is sampled, s."""
    return t.to(torch.float64).unsqueeze(-1) + _future_offsets(spec.future_points, spec.future_spacing, t.device)


@functools.lru_cache(maxsize=16)
def _future_offsets(points: int, spacing: float, device: torch.device) -> torch.Tensor:
    """(K,) offsets i * spacing s, float64 (cached: the observation is built every control period)."""
    return torch.arange(points, dtype=torch.float64, device=device) * spacing


def build_observation(spec: ObservationSpec, state: State, ref_future: torch.Tensor,
                      t: torch.Tensor | None = None) -> torch.Tensor:
    """(B, spec.dim) observation from the state and the future reference positions (B, K, 3);
    ``t`` (B,) s is needed only when ``spec.time_repeat`` > 0."""
    rpos = (ref_future.to(state.p.dtype) - state.p.unsqueeze(1)).flatten(1)
    if spec.attitude == "rotmat":
        att = quat_body_axes(state.q).flatten(1)  # body x, y, z axes in world = the columns of R
    else:
        att = state.q
    if not spec.time_repeat:
        return torch.cat((rpos, state.v, att), dim=-1)
    time = (t.to(state.p.dtype) / spec.episode_time).unsqueeze(-1).expand(-1, spec.time_repeat)
    return torch.cat((rpos, state.v, att, time), dim=-1)


def observe(spec: ObservationSpec, state: State, traj: Trajectory, t: torch.Tensor) -> torch.Tensor:
    """Observation of ``state`` tracking ``traj`` at trajectory time ``t`` (B,) s."""
    return build_observation(spec, state, traj.position(future_times(spec, t)), t)
