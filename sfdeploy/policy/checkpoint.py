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
    """Build the actor network described by the metadata and load its weights; the weights' shapes are checked
    against the metadata (observation size, hidden widths) before the network is built."""
    meta: PolicyMetadata = data["metadata"]
    weights = data.get("actor")
    if not isinstance(weights, dict) or not all(isinstance(v, torch.Tensor) for v in weights.values()):
        raise InputError("checkpoint: actor weights are not a mapping of tensors")
    with torch.device("meta"):  # shapes only, nothing allocated
        expected = {k: tuple(v.shape) for k, v in Actor(meta.observation.dim, tuple(meta.hidden), 4).state_dict().items()}
    got = {k: tuple(v.shape) for k, v in weights.items()}
    if got != expected:
        key = next((k for k in expected if got.get(k) != expected[k]), None) or next(k for k in got if k not in expected)
        if key == "input_norm.weight" and key in got:
            raise InputError(f"checkpoint: the metadata's observation has {meta.observation.dim} values but the network "
                             f"takes {got[key][0]}")
        raise InputError(f"checkpoint: actor weight {key} is {got.get(key, 'missing')}, the metadata "
                         f"(hidden {meta.hidden}, observation {meta.observation.dim}) needs {expected.get(key, 'none')}")
    if not all(bool(torch.isfinite(v).all()) for v in weights.values()):
        raise InputError("checkpoint: actor weights hold NaN or infinite values")
    actor = Actor(meta.observation.dim, tuple(meta.hidden), 4)
    actor.load_state_dict(weights)
    return actor.eval()
