"""Import the released SimpleFlight checkpoint (``deploy.pt``) into sfdeploy's format.

The file is read with weights_only=True and inert stand-ins for the tensordict
classes (:mod:`.safe_load`); the actor's flat parameter names are mapped onto
:class:`~.network.Actor`. The conventions it was trained under are fixed here:
42-value observation (10 future points 0.05 s apart, world velocity, rotation
matrix columns), rates a*180 deg/s, thrust clamp((a3+1)/2, 0, 0.9) of the
SimpleFlight Crazyflie's full thrust, control period 0.01 s.
"""

import datetime
import hashlib
import math
from pathlib import Path

import torch

from ..errors import InputError
from ..vehicle import VehicleModel
from .action import ActionScaling
from .metadata import PolicyMetadata
from .network import Actor
from .observation import ObservationSpec
from .safe_load import TENSORDICT_STAND_INS, safe_torch_load

RELEASED_SHA256 = "28a3ca3e40784414192eedfecb17d77ec71444828eada1b1e1cf2a0239fbeaba"

_NAME_MAP = {
    "module_encoder_0_weight": "input_norm.weight",
    "module_encoder_0_bias": "input_norm.bias",
    "module_act_dist_fc_mean_weight": "mean.weight",
    "module_act_dist_fc_mean_bias": "mean.bias",
    "module_act_dist_log_std": "log_std",
    **{f"module_encoder_1_layers_{i}_{w}": f"body.{i}.{w}" for i in (0, 2, 3, 5, 6, 8) for w in ("weight", "bias")},
}


def sha256_of(path: str | Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for chunk in iter(lambda: f.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


def read_simpleflight_actor(path: str | Path) -> dict[str, torch.Tensor]:
    """The actor parameters of a SimpleFlight checkpoint under :class:`Actor`'s names."""
    data = safe_torch_load(path, extra_globals=TENSORDICT_STAND_INS)
    try:
        flat = data["actor_params"].pickled_state["_parameters"]
    except (TypeError, KeyError, AttributeError):
        raise InputError(f"checkpoint {path}: no SimpleFlight actor parameters (expected actor_params)") from None
    missing = sorted(set(_NAME_MAP) - set(flat))
    if missing:
        raise InputError(f"checkpoint {path}: actor parameter {missing[0]} is missing")
    return {ours: flat[theirs].detach().float().cpu().clone() for theirs, ours in _NAME_MAP.items()}


def import_simpleflight(path: str | Path, vehicle: VehicleModel) -> tuple[PolicyMetadata, Actor]:
    """Read ``deploy.pt`` and return its metadata and actor (trained for ``vehicle``)."""
    state = read_simpleflight_actor(path)
    hidden = [state["body.0.weight"].shape[0], state["body.3.weight"].shape[0], state["body.6.weight"].shape[0]]
    spec = ObservationSpec()
    if state["input_norm.weight"].shape[0] != spec.dim:
        raise InputError(f"checkpoint {path}: actor input is {state['input_norm.weight'].shape[0]} wide, expected {spec.dim}")
    actor = Actor(spec.dim, tuple(hidden), 4)
    actor.load_state_dict(state)
    digest = sha256_of(path)
    meta = PolicyMetadata(
        name="simpleflight_released",
        observation=spec,
        action=ActionScaling(thrust_full_scale=vehicle.max_collective_thrust(), max_rate=math.pi, thrust_clip=0.9),
        hidden=hidden,
        control_period=0.01,
        vehicle=vehicle,
        provenance={
            "source": "thu-uav/SimpleFlight released checkpoint (checkpoint_8179417088, MIT licence)",
            "file": Path(path).name,
            "sha256": digest,
            "sha256_matches_release": digest == RELEASED_SHA256,
            "imported": datetime.date.today().isoformat(),
        },
    )
    return meta, actor.eval()
