"""The flight log: CSV, one row per control step, plus a YAML sidecar (``<name>.yaml``).

Columns (SI units, world ENU, body FLU, quaternion w, x, y, z):
``t, x, y, z, vx, vy, vz, qw, qx, qy, qz, wx, wy, wz, ref_x, ref_y, ref_z,
cmd_thrust, cmd_wx, cmd_wy, cmd_wz`` and, where known, ``t_host`` (host clock,
s since the epoch), ``t_vehicle`` (vehicle clock, s), ``m1..m4`` (motor command
0..1), ``rpm1..rpm4``, ``vbat`` (V), ``ax, ay, az`` (body specific force, m/s^2).

The writer flushes every row, so a crash or Ctrl-C leaves a complete,
readable file; the sidecar is written at the start and completed at the end.
"""

from __future__ import annotations

import io
import math
import re
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import yaml

from ..errors import InputError
from ..input_files import load_yaml
from ..validation import short, vector
from .csv_text import open_csv

REQUIRED_COLUMNS = (
    "t", "x", "y", "z", "vx", "vy", "vz", "qw", "qx", "qy", "qz", "wx", "wy", "wz",
    "ref_x", "ref_y", "ref_z", "cmd_thrust", "cmd_wx", "cmd_wy", "cmd_wz",
)
OPTIONAL_COLUMNS = (
    "t_host", "t_vehicle", "m1", "m2", "m3", "m4", "rpm1", "rpm2", "rpm3", "rpm4", "vbat", "ax", "ay", "az",
)


COLUMN_LIMITS: dict[str, float] = {
    "t": 1e7, "t_host": 1e11, "t_vehicle": 1e10,  # s
    **dict.fromkeys(("x", "y", "z", "ref_x", "ref_y", "ref_z"), 1e4),  # m
    **dict.fromkeys(("vx", "vy", "vz"), 1e3),  # m/s
    **dict.fromkeys(("qw", "qx", "qy", "qz"), 10.0),
    **dict.fromkeys(("wx", "wy", "wz", "cmd_wx", "cmd_wy", "cmd_wz"), 1e3),  # rad/s
    "cmd_thrust": 1e4,  # N
    **dict.fromkeys(("m1", "m2", "m3", "m4"), 10.0),  # command fraction (0..1 when valid)
    **dict.fromkeys(("rpm1", "rpm2", "rpm3", "rpm4"), 1e6),  # rpm
    "vbat": 1e3,  # V
    **dict.fromkeys(("ax", "ay", "az"), 1e5),  # m/s^2
}
"""Largest plausible |value| of each column (beyond it a value is a corrupt cell, not a measurement). Empty cells
(NaN) are allowed except in ``t``; an infinite value or one beyond its limit is refused by :func:`check_values`."""


def check_values(columns: dict[str, np.ndarray], where: str, row: str = "line", first: int = 2) -> None:
    """Refuse a log whose time column is not finite or any value is beyond :data:`COLUMN_LIMITS`; errors name the
    ``row`` ("line", "record") numbered from ``first``."""
    t = columns["t"]
    if not np.isfinite(t).all():
        i = int(np.argmax(~np.isfinite(t)))
        raise InputError(f"{where}: {row} {i + first}, column 't': {t[i]} is not a time")
    for name, x in columns.items():
        limit = COLUMN_LIMITS.get(name)
        if limit is None:
            continue
        with np.errstate(invalid="ignore"):
            bad = np.abs(x) > limit
        if bad.any():
            i = int(np.argmax(bad))
            raise InputError(f"{where}: {row} {i + first}, column {name!r}: {x[i]:g} is beyond the plausible "
                             f"|{name}| <= {limit:g}")


def _check_layout(meta: dict, where: str) -> None:
    """The sidecar fields the readers of a log act on: the motor layout of its m1..m4/rpm1..rpm4 columns."""
    if "rotor_angles_deg" in meta:
        vector(meta, "rotor_angles_deg", 4, -360.0, 360.0, "deg", f"{where}: ")
    dirs = meta.get("rotor_directions")
    if dirs is not None and (not isinstance(dirs, list) or len(dirs) != 4 or any(d not in (-1, 1) for d in dirs)
                             or any(isinstance(d, bool) for d in dirs)):
        raise InputError(f"{where}: rotor_directions: expected 4 values each -1 or 1, got {short(dirs)}")
    if not isinstance(meta.get("motor_order", ""), str):
        raise InputError(f"{where}: motor_order: expected text, got {short(meta['motor_order'])}")


def sidecar_path(csv_path: str | Path) -> Path:
    """The YAML sidecar that belongs to a log CSV."""
    return Path(csv_path).with_suffix(".yaml")


class FlightLogWriter:
    """Writes a flight log row by row; use as a context manager or call :meth:`close`."""

    def __init__(self, path: str | Path, extra_columns: tuple[str, ...] = (), meta: dict | None = None):
        unknown = [c for c in extra_columns if c not in OPTIONAL_COLUMNS]
        if unknown:
            raise ValueError(f"unknown flight-log column {unknown[0]!r}")
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self.columns = REQUIRED_COLUMNS + tuple(c for c in OPTIONAL_COLUMNS if c in extra_columns)
        self.meta = dict(meta or {})
        self.rows = 0
        self._file = open(self.path, "w", newline="", buffering=1)
        self._file.write(",".join(self.columns) + "\n")
        self._write_sidecar(complete=False)

    def write(self, row: dict[str, float]) -> None:
        """Append one row; missing optional values are written empty."""
        self._file.write(",".join(_fmt(row.get(c)) for c in self.columns) + "\n")
        self.rows += 1

    def close(self, summary: dict | None = None) -> None:
        """Flush, close and complete the sidecar with ``summary``. Safe to call twice."""
        if self._file.closed:
            return
        self._file.flush()
        self._file.close()
        if summary:
            self.meta["summary"] = summary
        self._write_sidecar(complete=True)

    def _write_sidecar(self, complete: bool) -> None:
        meta = {**self.meta, "log": self.path.name, "rows": self.rows, "complete": complete}
        sidecar_path(self.path).write_text(yaml.safe_dump(_plain(meta), sort_keys=False))

    def __enter__(self) -> "FlightLogWriter":
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def _fmt(v: float | None) -> str:
    if v is None:
        return ""
    return repr(float(v)) if math.isfinite(float(v)) else str(float(v))


def _plain(x):
    """Make numpy scalars and tuples YAML-safe."""
    if isinstance(x, dict):
        return {str(k): _plain(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_plain(v) for v in x]
    if isinstance(x, np.generic):
        return x.item()
    return x


def _as_numbers(body: str, width: int) -> np.ndarray | None:
    """The data lines as floats (empty cells NaN) parsed in one go by numpy, or None if any line or cell
    is malformed (then the caller parses cell by cell to name the problem)."""
    if not body.strip():
        return None
    if ",," in body or ",\n" in body or "\n," in body or body.startswith(",") or body.endswith(","):
        body = re.sub(r"(?m)(?<=,)(?=,|$)|^(?=,)", "nan", body)  # empty cells
    try:
        data = np.loadtxt(io.StringIO(body), delimiter=",", ndmin=2, dtype=np.float64)
    except ValueError:
        return None
    return data if data.shape[1] == width else None


@dataclass
class FlightLog:
    """A flight log in memory: ``columns`` maps names to float arrays of equal length; ``meta`` the sidecar."""

    columns: dict[str, np.ndarray]
    meta: dict = field(default_factory=dict)
    path: Path | None = None

    def __getitem__(self, name: str) -> np.ndarray:
        return self.columns[name]

    def __contains__(self, name: str) -> bool:
        return name in self.columns

    def __len__(self) -> int:
        return len(self.columns["t"])

    def stack(self, *names: str) -> np.ndarray:
        """(N, len(names)) array of the named columns."""
        return np.stack([self.columns[n] for n in names], axis=-1)


def read_flight_log(path: str | Path) -> FlightLog:
    """Read a flight-log CSV (and its sidecar if present). Raises InputError naming the problem.

    A final line cut short by a crash is dropped with a note in ``meta['truncated_rows']``.
    """
    p = Path(path)
    text, header, reader = open_csv(p, f"flight log {p}")
    missing = [c for c in REQUIRED_COLUMNS if c not in header]
    if missing:
        raise InputError(f"flight log {p}: missing column {missing[0]!r}")
    truncated = 0
    data = _as_numbers(text.partition("\n")[2], len(header))
    rows = [] if data is not None else list(reader)  # the slow path finds and names a bad cell
    if rows and len(rows[-1]) != len(header) and not text.endswith("\n"):
        rows.pop()
        truncated = 1
    if data is None:
        data = np.full((len(rows), len(header)), np.nan)
    for i, row in enumerate(rows):
        if len(row) != len(header):
            raise InputError(f"flight log {p}: line {i + 2} has {len(row)} fields, expected {len(header)}")
        for j, cell in enumerate(row):
            if cell == "":
                continue
            try:
                data[i, j] = float(cell)
            except ValueError:
                raise InputError(f"flight log {p}: line {i + 2}, column {header[j]!r}: {cell!r} is not a number") from None
    if len(data) == 0:
        raise InputError(f"flight log {p}: no data rows")
    meta = {}
    side = sidecar_path(p)
    if side.is_file():
        where = f"flight log {p}: sidecar {side.name}"
        meta = load_yaml(side, where)
        meta = {} if meta is None else meta
        if not isinstance(meta, dict):
            raise InputError(f"{where}: expected a YAML mapping, not {type(meta).__name__}")
        _check_layout(meta, where)
    meta["truncated_rows"] = truncated
    cols = {h: data[:, j] for j, h in enumerate(header) if not (h in OPTIONAL_COLUMNS and np.isnan(data[:, j]).all())}
    check_values(cols, f"flight log {p}")
    return FlightLog(columns=cols, meta=meta, path=p)
