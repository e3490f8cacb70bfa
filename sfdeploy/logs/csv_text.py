"""Opening a CSV file for the log readers: existence, size, emptiness and the header, with one-line errors."""

from __future__ import annotations

import csv
import io
from collections.abc import Iterator
from pathlib import Path

from ..errors import InputError
from ..input_files import CSV_MAX_BYTES, read_text


def open_csv(path: Path, where: str) -> tuple[str, list[str], Iterator[list[str]]]:
    """(text, header with cells stripped, the rows after the header) of ``path``.

    ``where`` names the file in errors ("flight log x.csv"); a missing, empty or oversized file, and a row the
    csv module refuses (a field over its 131,072-character limit, a NUL byte), raise InputError.
    """
    text = read_text(path, where, CSV_MAX_BYTES, errors="replace")
    if not text.strip():
        raise InputError(f"{where}: empty file")
    rows = _rows(csv.reader(io.StringIO(text)), where)
    return text, [h.strip() for h in next(rows)], rows


def _rows(reader, where: str) -> Iterator[list[str]]:
    """The reader's rows, a csv.Error turned into an InputError naming the line."""
    while True:
        try:
            row = next(reader)
        except StopIteration:
            return
        except csv.Error as e:
            raise InputError(f"{where}: line {reader.line_num}: {e}") from None
        yield row
