"""The companion-computer bundle of the Air platform (``sfdeploy export --platform air``).

A bundle directory holds what the Orin beside the PX4 needs to fly:
- ``policy.ts``, ``metadata.json``, ``checkpoint.pt``: the policy as :func:`sfdeploy.policy.export_bundle`
  writes it (TorchScript actor with embedded metadata, metadata, weights);
- ``vehicle.yaml``: the Air vehicle model the link converts commands with;
- ``px4_thrust.yaml``: the thrust mapping N <-> PX4 normalised thrust (:mod:`sfdeploy.px4.thrust`) and the
  PX4 parameters it assumes (THR_MDL_FAC, MPC_THR_HOVER, MC_BAT_SCALE_EN).
``sfdeploy fly --policy BUNDLE`` takes the bundle's vehicle.yaml unless ``--vehicle`` is given.
"""

from __future__ import annotations

import math
from pathlib import Path

import torch
import yaml

from ..control import PolicyController
from ..errors import InputError
from ..input_files import load_yaml
from ..policy import LoadedPolicy, PolicyMetadata, load_policy
from ..policy.export import export_vehicle_bundle
from ..policy.network import Actor
from ..trajectories import make_trajectory
from ..types import State
from ..vehicle import VehicleModel
from .thrust import Px4Thrust, px4_thrust_for

THRUST_FILE = "px4_thrust.yaml"


def write_air_bundle(out_dir: str | Path, meta: PolicyMetadata, actor: Actor, vehicle: VehicleModel,
                     extra: dict | None = None) -> Path:
    """Write the policy files, vehicle.yaml and px4_thrust.yaml into ``out_dir``; returns the directory."""
    d = export_vehicle_bundle(out_dir, meta, actor, vehicle, extra=extra)
    thrust = px4_thrust_for(vehicle)
    header = ("# Collective thrust N <-> PX4 normalised thrust (sfdeploy.px4.thrust). Set these PX4 parameters\n"
              "# on the vehicle: " + ", ".join(f"{k} = {v}" for k, v in thrust.px4_params().items()) + "\n")
    (d / THRUST_FILE).write_text(header + yaml.safe_dump(thrust.to_dict(), sort_keys=False))
    return d


def load_bundle_thrust(bundle: str | Path) -> Px4Thrust:
    """The px4_thrust.yaml of a bundle."""
    f = Path(bundle) / THRUST_FILE
    if not f.is_file():
        raise InputError(f"bundle {bundle}: no {THRUST_FILE} (export it with 'sfdeploy export --platform air')")
    return Px4Thrust.from_dict(load_yaml(f, str(f)), field=str(f))


def check_bundle(bundle: str | Path, samples: int = 256, seed: int = 0) -> dict:
    """Load the bundle as the companion computer would and run it: random observations and a hover at the
    figure-eight start must give finite actions, and the hover command a PX4 thrust inside [0, 1]."""
    policy: LoadedPolicy = load_policy(bundle)
    thrust = load_bundle_thrust(bundle)
    g = torch.Generator().manual_seed(seed)
    obs = torch.randn(samples, policy.metadata.observation.dim, generator=g)
    with torch.inference_mode():
        actions = policy.module(obs)
    if actions.shape != (samples, 4) or not bool(torch.isfinite(actions).all()):
        raise InputError(f"bundle {bundle}: the policy gives non-finite or misshaped actions {tuple(actions.shape)}")
    track = make_trajectory("figure8", "normal")
    start = track.start()
    hover = State(p=start, q=torch.tensor([[1.0, 0.0, 0.0, 0.0]]), v=torch.zeros(1, 3), w=torch.zeros(1, 3))
    cmd = PolicyController(policy).act(hover, track, torch.zeros(1, dtype=torch.float64))
    t = float(thrust.to_normalized(cmd.thrust[0], thrust.battery_nominal))
    if not (bool(cmd.is_finite().all()) and 0.0 <= t <= 1.0 and math.isfinite(t)):
        raise InputError(f"bundle {bundle}: the hover command {cmd.as_tensor()[0].tolist()} is not usable")
    return {"samples": samples, "finite": True, "action_min": float(actions.min()), "action_max": float(actions.max()),
            "hover_thrust_N": float(cmd.thrust[0]), "hover_px4_thrust": t, "weight_N": thrust.weight,
            "px4_hover_thrust": thrust.hover_thrust(), "hover_rates_rad_s": cmd.rates[0].tolist()}
