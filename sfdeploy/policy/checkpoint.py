"""sfdeploy's own checkpoint format: plain tensors and JSON-able metadata, safe to load.

A checkpoint is a torch zip file holding the dict
``{"format": "sfdeploy-checkpoint", "version": 1, "metadata": {...}, "actor": state_dict,
"critic": state_dict or None, "extra": {...}}`` where every value is a tensor,
number, string, list or dict, so ``torch.load(weights_only=True)`` reads it.
"""

from pathlib import Path

import torch

from ..errors import InputError
from .metadata import PolicyMetadata
from .network import Actor
from .safe_load import safe_torch_load

FORMAT = "sfdeploy-checkpoint"
VERSION = 1


def save_checkpoint(path: str | Path, metadata: PolicyMetadata, actor: Actor, critic: torch.nn.Module | None = None,
                    extra: dict | None = None) -> Path:
    """Write a checkpoint (tensors on CPU)."""
    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    cpu = lambda sd: {k: v.detach().cpu().clone() for k, v in sd.items()}  # noqa: E731
    torch.save({"format": FORMAT, "version": VERSION, "metadata": metadata.to_dict(), "actor": cpu(actor.state_dict()),
                "critic": None if critic is None else cpu(critic.state_dict()), "extra": extra or {}}, p)
    return p


def load_checkpoint(path: str | Path) -> dict:
    """Read and check a checkpoint; returns the dict with ``metadata`` parsed into PolicyMetadata."""
    data = safe_torch_load(path)
    if not isinstance(data, dict) or data.get("format") != FORMAT:
        raise InputError(f"checkpoint {path}: not an sfdeploy checkpoint (import SimpleFlight files with "
                         "'sfdeploy policy import')")
    if data.get("version") != VERSION:
        raise InputError(f"checkpoint {path}: format version {data.get('version')} is not supported (expected {VERSION})")
    data["metadata"] = PolicyMetadata.from_dict(data["metadata"])
    return data


def actor_from_checkpoint(data: dict) -> Actor:
    """Build the actor network described by the metadata and load its weights."""
    meta: PolicyMetadata = data["metadata"]
    actor = Actor(meta.observation.dim, tuple(meta.hidden), 4)
    try:
        actor.load_state_dict(data["actor"])
    except RuntimeError as e:
        raise InputError(f"checkpoint: actor weights do not match the metadata ({str(e).splitlines()[0][:100]})") from None
    return actor.eval()
