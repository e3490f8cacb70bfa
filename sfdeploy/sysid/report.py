"""The result of a calibration: a table of fitted values with uncertainty, unit and fit RMS, and provenance.

Each :class:`FitValue` may name the vehicle-model field it sets (``field``); the
update step (:mod:`sfdeploy.sysid.update`) writes those, with the report's
provenance (source file, date, method), into a vehicle file.
"""

from __future__ import annotations

import datetime as _dt
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any


def _num(x: float | None) -> float | None:
    return None if x is None else float(x)


@dataclass
class FitValue:
    """One fitted (or derived) number.

    ``std`` is its standard error (same unit), ``rms`` the RMS residual of the fit that produced it
    (``rms_unit``). ``excited`` False means the data did not determine it: it is reported, not written.
    ``field`` is the vehicle-model field it sets (None: report only), ``field_value`` what to write
    there when that is not simply ``value`` (a whole thrust map, a 3x3 inertia).
    """

    name: str
    value: float
    std: float | None
    unit: str
    rms: float | None = None
    rms_unit: str = ""
    method: str = ""
    note: str = ""
    excited: bool = True
    field: str | None = None
    field_value: Any = None

    def to_dict(self) -> dict:
        return {
            "name": self.name, "value": _num(self.value), "std": _num(self.std), "unit": self.unit,
            "rms": _num(self.rms), "rms_unit": self.rms_unit, "method": self.method, "note": self.note,
            "excited": bool(self.excited),
            "field": self.field,
        }


@dataclass
class FitReport:
    """All values of one calibration run, with where they came from."""

    title: str
    source: str
    method: str
    values: list[FitValue] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)
    counts: dict[str, int] = field(default_factory=dict)  # e.g. samples used / rejected
    date: str = field(default_factory=lambda: _dt.date.today().isoformat())
    plots: list[Path] = field(default_factory=list)
    data: dict = field(default_factory=dict)  # arrays for plotting (not serialised)

    def add(self, v: FitValue) -> FitValue:
        self.values.append(v)
        return v

    def get(self, name: str) -> FitValue:
        for v in self.values:
            if v.name == name:
                return v
        raise KeyError(name)

    def provenance(self, value: FitValue) -> dict:
        """{source, date, method} for one value, as recorded in the vehicle file."""
        return {"source": self.source, "date": self.date, "method": value.method or self.method}

    def to_dict(self) -> dict:
        return {
            "title": self.title, "source": self.source, "method": self.method, "date": self.date,
            "values": [v.to_dict() for v in self.values], "counts": dict(self.counts), "notes": list(self.notes),
            "plots": [str(p) for p in self.plots],
        }


def fmt_num(x: float | None, digits: int = 4) -> str:
    """A number for the table: 4 significant digits, '-' for None, 'nan' for NaN."""
    if x is None:
        return "-"
    if isinstance(x, float) and not math.isfinite(x):
        return "nan" if math.isnan(x) else "inf"
    return f"{x:.{digits}g}"


def render_table(report: FitReport):
    """A rich Table of the report's values."""
    from rich.table import Table

    t = Table(title=report.title, title_justify="left")
    for col, kw in (("quantity", {"no_wrap": True}), ("value", {"justify": "right", "no_wrap": True}),
                    ("± std", {"justify": "right", "no_wrap": True}), ("unit", {"no_wrap": True}),
                    ("fit RMS", {"justify": "right", "no_wrap": True}), ("note", {})):
        t.add_column(col, **kw)
    for v in report.values:
        rms = "-" if v.rms is None else f"{fmt_num(v.rms, 3)} {v.rms_unit}".strip()
        name = v.name if v.excited else f"[yellow]{v.name}[/yellow]"
        note = v.note if v.excited else f"[yellow]not excited[/yellow]{': ' + v.note if v.note else ''}"
        t.add_row(name, fmt_num(v.value), fmt_num(v.std, 2), v.unit, rms, note)
    return t
