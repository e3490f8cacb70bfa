"""Reading checkpoints without running code from them.

Everything goes through ``torch.load(weights_only=True)``: only tensors,
containers and allow-listed globals are rebuilt; a pickle that names any other
global (``os.system``, a ``__reduce__`` payload...) is refused. The released
SimpleFlight checkpoint pickles tensordict classes; those names are mapped to
inert stand-ins that only hold the pickled state, so tensordict is not needed.
"""

import pickle
import re
import zipfile
from pathlib import Path

import torch

from ..errors import InputError, UnsafeCheckpointError


ARCHIVE_LIMITS = {"file_bytes": 256 * 2**20, "uncompressed_bytes": 256 * 2**20, "entries": 10_000}


def check_archive(path: Path, what: str = "checkpoint") -> None:
    """Refuse a torch zip archive (checkpoint or TorchScript) that is missing, not a zip, or beyond ARCHIVE_LIMITS."""
    if not path.is_file():
        raise InputError(f"{what} {path}: not found")
    size = path.stat().st_size
    if size > ARCHIVE_LIMITS["file_bytes"]:
        raise InputError(f"{what} {path}: {size / 2**20:.0f} MiB is larger than the "
                         f"{ARCHIVE_LIMITS['file_bytes'] // 2**20} MiB limit")
    try:
        with zipfile.ZipFile(path) as z:
            entries = z.infolist()
    except (zipfile.BadZipFile, OSError, ValueError, EOFError):
        raise InputError(f"{what} {path}: truncated or not a torch zip archive") from None
    if len(entries) > ARCHIVE_LIMITS["entries"]:
        raise InputError(f"{what} {path}: {len(entries)} archive entries, more than {ARCHIVE_LIMITS['entries']}")
    total = sum(e.file_size for e in entries)
    if total > ARCHIVE_LIMITS["uncompressed_bytes"]:
        raise InputError(f"{what} {path}: expands to {total / 2**20:.0f} MiB, more than the "
                         f"{ARCHIVE_LIMITS['uncompressed_bytes'] // 2**20} MiB limit")


class InertObject:
    """Stand-in for a pickled class: keeps the pickled state, runs nothing."""

    def __setstate__(self, state: object) -> None:
        self.__dict__["pickled_state"] = state


TENSORDICT_STAND_INS = [
    (InertObject, "tensordict.tensordict.TensorDict"),
    (InertObject, "tensordict.nn.params.TensorDictParams"),
    (dict, "tensordict.utils._StringOnlyDict"),
]


def safe_torch_load(path: str | Path, extra_globals: list | None = None) -> object:
    """torch.load with weights_only=True on CPU; one-line errors for missing, truncated and unsafe files."""
    p = Path(path)
    check_archive(p)
    try:
        with torch.serialization.safe_globals(extra_globals or []):
            return torch.load(p, map_location="cpu", weights_only=True)
    except pickle.UnpicklingError as e:
        found = re.search(r"GLOBAL ([\w.]+)|[Uu]nsupported global: ([\w.]+)", str(e))
        name = next((g for g in found.groups() if g), None) if found else None
        name = name or "a global outside the allow-list"
        raise UnsafeCheckpointError(f"checkpoint {p}: refused, it would load {name} (possible code execution)") from None
    except (RuntimeError, EOFError, KeyError, zipfile.BadZipFile, ValueError) as e:
        raise InputError(f"checkpoint {p}: truncated or corrupt ({str(e).splitlines()[0][:80]})") from None
