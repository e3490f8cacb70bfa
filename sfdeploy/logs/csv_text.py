"""Opening a CSV file for the log readers: existence, emptiness and the header, with one-line errors."""

from __future__ import annotations

import csv
import io
from collections.abc import Iterator
from pathlib import Path

from ..errors import InputError


def open_csv(path: Path, where: str) -> tuple[str, list[str], Iterator[list[str]]]:
    """(text, header with cells stripped, a csv reader positioned after the header) of ``path``.

    ``where`` names the file in errors ("flight log x.csv"); a missing or empty file raises InputError.
    """
    if not path.is_file():
        raise InputError(f"{where}: not found")
    text = path.read_text(errors="replace")
    if not text.strip():
        raise InputError(f"{where}: empty file")
    reader = csv.reader(io.StringIO(text))
    return text, [h.strip() for h in next(reader)], reader
