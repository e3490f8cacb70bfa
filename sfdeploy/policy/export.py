"""Policy bundles: export to TorchScript with metadata, and load for flight.

A bundle directory holds
- ``policy.ts``: the TorchScript actor (observation -> action in [-1, 1]^4),
  with the metadata embedded as the extra file ``metadata.json``;
- ``metadata.json``: the same metadata, for people and other tools;
- ``checkpoint.pt``: sfdeploy's checkpoint (weights + metadata) for training/resume.
"""

import json
import warnings
from dataclasses import dataclass
from pathlib import Path

import torch

from ..errors import InputError
from .checkpoint import actor_from_checkpoint, load_checkpoint, save_checkpoint
from .metadata import PolicyMetadata
from .network import Actor

EXPORT_TOLERANCE = 1e-6  # max |TorchScript - eager| action difference an export may have
TS_NAME = "policy.ts"
META_NAME = "metadata.json"
CKPT_NAME = "checkpoint.pt"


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
    with warnings.catch_warnings():  # TorchScript is deprecated in torch 2.10+, but it is what deployment uses
        warnings.simplefilter("ignore", DeprecationWarning)
        scripted = torch.jit.script(actor.cpu().eval())
    scripted.save(str(d / TS_NAME), _extra_files={META_NAME: meta_json})
    (d / META_NAME).write_text(meta_json + "\n")
    return d


def export_difference(bundle: str | Path, actor: Actor, n: int = 10_000, seed: int = 0) -> float:
    """Max |action| difference between a bundle's ``policy.ts`` and the eager ``actor`` over ``n``
    random standard-normal observations (actions in [-1, 1])."""
    ts = load_policy(bundle)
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


def load_policy(path: str | Path, device: str | torch.device = "cpu") -> LoadedPolicy:
    """Load a bundle directory, a ``policy.ts`` or an sfdeploy ``checkpoint.pt``."""
    p = Path(path)
    if p.is_dir():
        p = p / TS_NAME
    if not p.is_file():
        raise InputError(f"policy {path}: not found (expected a bundle directory, {TS_NAME} or {CKPT_NAME})")
    if p.suffix == ".pt":
        data = load_checkpoint(p)
        return LoadedPolicy(actor_from_checkpoint(data).to(device), data["metadata"], p)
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
    except json.JSONDecodeError:
        raise InputError(f"policy {p}: embedded {META_NAME} is not valid JSON") from None
    return LoadedPolicy(module.eval(), meta, p)
