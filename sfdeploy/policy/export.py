"""Policy bundles: export to TorchScript with metadata, and load for flight.

A bundle directory holds
- ``policy.ts``: the TorchScript actor (observation -> action in [-1, 1]^4),
  with the metadata embedded as the extra file ``metadata.json``, for runtimes outside sfdeploy;
- ``metadata.json``: the same metadata, for people and other tools;
- ``checkpoint.pt``: sfdeploy's checkpoint (weights + metadata), what sfdeploy itself loads;
- for a platform bundle (``sfdeploy export --platform``) also ``vehicle.yaml``: the vehicle model it is
  for, which ``sfdeploy fly --policy BUNDLE`` takes unless ``--vehicle`` is given.

Loading runs no code from the folder: :func:`load_policy` reads ``checkpoint.pt`` with
``torch.load(weights_only=True)``, validates the metadata, rebuilds the network and compiles
its own TorchScript. A TorchScript file cannot be made safe to load (its ``forward`` and
``__setstate__`` are programs that can read and write files), so a ``policy.ts`` is loaded only
with ``trust_torchscript=True`` (``--trust-torchscript`` on the command line).
"""

import json
import warnings
from dataclasses import dataclass
from pathlib import Path

import torch

from ..errors import InputError
from ..vehicle import VehicleModel, save_vehicle
from .checkpoint import actor_from_checkpoint, load_checkpoint, save_checkpoint
from .safe_load import check_archive
from .metadata import PolicyMetadata
from .network import Actor

EXPORT_TOLERANCE = 1e-6  # max |TorchScript - eager| action difference an export may have
TS_NAME = "policy.ts"
META_NAME = "metadata.json"
CKPT_NAME = "checkpoint.pt"
VEHICLE_NAME = "vehicle.yaml"


@dataclass
class LoadedPolicy:
    """A policy ready to run: ``module(obs) -> action`` plus its metadata."""

    module: torch.nn.Module
    metadata: PolicyMetadata
    path: Path


def export_bundle(out_dir: str | Path, metadata: PolicyMetadata, actor: Actor, critic: torch.nn.Module | None = None,
                  extra: dict | None = None) -> Path:
    """Write checkpoint.pt, policy.ts and metadata.json into ``out_dir``; returns the directory."""
    d = Path(out_dir)
    d.mkdir(parents=True, exist_ok=True)
    save_checkpoint(d / CKPT_NAME, metadata, actor, critic, extra)
    meta_json = json.dumps(metadata.to_dict(), indent=1)
    scripted = compile_actor(actor)
    scripted.save(str(d / TS_NAME), _extra_files={META_NAME: meta_json})
    (d / META_NAME).write_text(meta_json + "\n")
    return d


def export_vehicle_bundle(out_dir: str | Path, metadata: PolicyMetadata, actor: Actor, vehicle: VehicleModel,
                          extra: dict | None = None) -> Path:
    """:func:`export_bundle` plus ``vehicle.yaml``, for a policy whose metadata is for ``vehicle`` (trained for it
    or retargeted to it, :mod:`.retarget`); returns the directory."""
    if metadata.vehicle is None or metadata.vehicle.name != vehicle.name:
        trained = "an unknown vehicle" if metadata.vehicle is None else f"vehicle {metadata.vehicle.name}"
        raise InputError(f"policy {metadata.name} was trained for {trained}, not {vehicle.name} "
                         "(train one for this vehicle, or retarget it)")
    d = export_bundle(out_dir, metadata, actor, extra=extra)
    save_vehicle(vehicle, d / VEHICLE_NAME, header=f"vehicle model of this bundle ({vehicle.name})")
    return d


def bundle_vehicle_path(policy: str | Path) -> Path | None:
    """The vehicle.yaml of the bundle that ``policy`` (a directory or a file in it) belongs to, if any."""
    p = Path(policy)
    d = p if p.is_dir() else p.parent
    f = d / VEHICLE_NAME
    return f if f.is_file() else None


def export_difference(bundle: str | Path, actor: Actor, n: int = 10_000, seed: int = 0) -> float:
    """Max |action| difference between the ``policy.ts`` sfdeploy just wrote into ``bundle`` and the eager ``actor``
    over ``n`` random standard-normal observations (actions in [-1, 1])."""
    ts = load_torchscript(Path(bundle) / TS_NAME)
    obs = torch.randn(n, ts.metadata.observation.dim, generator=torch.Generator().manual_seed(seed))
    with torch.no_grad():
        return (ts.module(obs) - actor.cpu().eval()(obs)).abs().max().item()


def checked_export(out_dir: str | Path, metadata: PolicyMetadata, actor: Actor, **kwargs) -> tuple[Path, float]:
    """:func:`export_bundle`, then :func:`export_difference`; an export beyond ``EXPORT_TOLERANCE`` is an error."""
    d = export_bundle(out_dir, metadata, actor, **kwargs)
    diff = export_difference(d, actor)
    if not diff < EXPORT_TOLERANCE:
        raise InputError(f"export {d}: TorchScript actions differ from the network's by {diff:.2e} "
                         f"(tolerance {EXPORT_TOLERANCE:g})")
    return d, diff


def load_policy(path: str | Path, device: str | torch.device = "cpu", trust_torchscript: bool = False) -> LoadedPolicy:
    """Load a bundle directory or an sfdeploy ``checkpoint.pt`` (weights only; the network is rebuilt from the
    metadata and compiled here), or, with ``trust_torchscript``, a ``policy.ts`` (which runs code from the file)."""
    p = Path(path)
    if p.is_dir():
        p = next((p / n for n in (CKPT_NAME, TS_NAME) if (p / n).is_file()), p / CKPT_NAME)
    if not p.is_file():
        raise InputError(f"policy {path}: not found (expected a bundle directory, {CKPT_NAME} or {TS_NAME})")
    if p.suffix == ".pt":
        data = load_checkpoint(p)
        return LoadedPolicy(compile_actor(actor_from_checkpoint(data)).to(device), data["metadata"], p)
    if not trust_torchscript:
        raise InputError(f"policy {p}: a TorchScript file runs code when loaded, so it is not loaded by default; give "
                         f"the bundle's {CKPT_NAME}, or pass `trust_torchscript` if you trust where it came from")
    return load_torchscript(p, device)


def compile_actor(actor: Actor) -> torch.jit.ScriptModule:
    """sfdeploy's own TorchScript of ``actor`` (eval mode, CPU): the module :func:`export_bundle` writes as policy.ts."""
    with warnings.catch_warnings():  # TorchScript is deprecated in torch 2.10+, but it is what deployment uses
        warnings.simplefilter("ignore", DeprecationWarning)
        return torch.jit.script(actor.cpu().eval())


def load_torchscript(p: Path, device: str | torch.device = "cpu") -> LoadedPolicy:
    """Load a ``policy.ts`` with its embedded metadata. Runs code from the file: only for files sfdeploy wrote or the
    user trusts. The metadata is validated and the module tried on one observation before it is returned."""
    check_archive(p, "policy")
    extra = {META_NAME: ""}
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", DeprecationWarning)
            module = torch.jit.load(str(p), map_location=device, _extra_files=extra)
    except (RuntimeError, ValueError) as e:
        raise InputError(f"policy {p}: truncated or not a TorchScript file ({str(e).splitlines()[0][:80]})") from None
    if not extra[META_NAME]:
        raise InputError(f"policy {p}: no embedded {META_NAME}; export it with sfdeploy")
    try:
        meta = PolicyMetadata.from_dict(json.loads(extra[META_NAME]))
    except (json.JSONDecodeError, UnicodeDecodeError, RecursionError):
        raise InputError(f"policy {p}: embedded {META_NAME} is not valid JSON") from None
    except InputError as e:
        raise InputError(f"policy {p}: embedded {e}") from None
    params = list(module.parameters())
    if not params:
        raise InputError(f"policy {p}: the TorchScript module has no parameters (not an sfdeploy actor)")
    obs = torch.zeros(1, meta.observation.dim, device=params[0].device)
    try:
        with torch.inference_mode():
            action = module(obs)
    except Exception as e:  # a foreign module can fail in any way; report it in one line
        raise InputError(f"policy {p}: fails on a {meta.observation.dim}-value observation (the embedded observation "
                         f"size): {str(e).splitlines()[0][:80] if str(e) else type(e).__name__}") from None
    if not isinstance(action, torch.Tensor) or tuple(action.shape) != (1, 4) or not bool(torch.isfinite(action).all()):
        raise InputError(f"policy {p}: a {meta.observation.dim}-value observation does not give 4 finite actions")
    return LoadedPolicy(module.eval(), meta, p)
