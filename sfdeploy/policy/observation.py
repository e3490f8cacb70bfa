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

from ..errors import InputError
from ..frames import quat_body_axes
from ..trajectories import Trajectory
from ..types import State
from ..validation import integer, mapping, number

OBSERVATION_BOUNDS = {"future_points": (1, 100), "future_spacing": (1e-3, 1.0), "time_repeat": (0, 64),
                      "episode_time": (0.1, 3600.0)}  # documented limits of the metadata fields (counts, s)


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
    def from_dict(d: object, field: str = "observation") -> "ObservationSpec":
        """Parse and validate the metadata form (bounds in :data:`OBSERVATION_BOUNDS`); a ``dim`` given must agree."""
        d = mapping(d, field)
        p = field + "."
        attitude = d.get("attitude")
        if attitude not in ("rotmat", "quat"):
            raise InputError(f"{p}attitude: {attitude!r} is not rotmat or quat")
        b = OBSERVATION_BOUNDS
        spec = ObservationSpec(future_points=integer(d, "future_points", *b["future_points"], p),
                               future_spacing=number(d, "future_spacing", *b["future_spacing"], "s", p),
                               attitude=attitude, time_repeat=integer(d, "time_repeat", *b["time_repeat"], p, default=0),
                               episode_time=number(d, "episode_time", *b["episode_time"], "s", p) if "episode_time" in d
                               else 10.0)
        if "dim" in d and d["dim"] != spec.dim:
            raise InputError(f"{p}dim: {d['dim']!r} does not match the layout ({spec.dim} values)")
        return spec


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
