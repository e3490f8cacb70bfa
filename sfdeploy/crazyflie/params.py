"""Firmware parameter sets (``firmware_params/*.yaml``): load, validate, push, pull and diff over cflib.

A set is a YAML file::

    description: SimpleFlight rate mode
    params:
      flightmode.stabModeRoll: 0

Every entry is checked before anything is written: the name must be on the
vehicle (cflib's param TOC; a near miss is suggested), writable, the value a
finite number that fits the parameter's type, and inside the plausible range
of :data:`PARAM_LIMITS` where one is known. One wrong entry and nothing is
written; the error names every wrong entry.
"""

from __future__ import annotations

import difflib
import fnmatch
import math
import re
import struct
import threading
from dataclasses import dataclass
from pathlib import Path


from ..errors import InputError, LinkError
from ..input_files import load_yaml
from ..paths import FIRMWARE_PARAMS_DIR, display, resolve
from ..validation import check_keys, short
from . import crtp

PARAM_LIMITS: dict[str, tuple[float, float]] = {
    "flightmode.stabMode*": (0, 1),
    "pid_rate.*_kp": (0.0, 2000.0),
    "pid_rate.*_ki": (0.0, 2000.0),
    "pid_rate.*_kd": (0.0, 100.0),
    "pid_attitude.*_kp": (0.0, 100.0),
    "pid_attitude.*_ki": (0.0, 100.0),
    "pid_attitude.*_kd": (0.0, 10.0),
    "stabilizer.estimator": (0, 3),
    "stabilizer.controller": (0, 4),
    "stabilizer.stop": (0, 1),
    "commander.enHighLevel": (0, 1),
    "kalman.resetEstimation": (0, 1),
    "kalman.initial[XYZ]": (-100.0, 100.0),
    "kalman.initialYaw": (-math.pi, math.pi),
    "locSrv.ext*StdDev": (1e-5, 10.0),
}
"""Plausible ranges of the parameters sfdeploy sets (fnmatch patterns on ``group.name``)."""

FLOAT_TOLERANCE = 1e-6
"""Relative tolerance when comparing a float parameter with its value on the vehicle (float32 storage)."""


@dataclass(frozen=True)
class ParamSet:
    """A named set of firmware parameter values (``group.name`` -> number)."""

    name: str
    path: Path
    description: str
    values: dict[str, float]


@dataclass(frozen=True)
class ParamChange:
    name: str
    before: float | None
    after: float


def set_path(name_or_path: str) -> Path:
    """``simpleflight_rate_mode`` -> firmware_params/simpleflight_rate_mode.yaml; a path stays a path."""
    p = Path(name_or_path)
    if p.suffix in (".yaml", ".yml") or p.parent != Path("."):
        return resolve(p)
    return FIRMWARE_PARAMS_DIR / f"{name_or_path}.yaml"


PARAM_NAME = re.compile(r"[A-Za-z0-9_]{1,30}\.[A-Za-z0-9_]{1,30}")  # group.name as in the firmware's param TOC


def available_sets() -> list[str]:
    return sorted(p.stem for p in FIRMWARE_PARAMS_DIR.glob("*.yaml"))


def limit_for(name: str) -> tuple[float, float] | None:
    return next((rng for pattern, rng in PARAM_LIMITS.items() if fnmatch.fnmatchcase(name, pattern)), None)


def load_param_set(name_or_path: str) -> ParamSet:
    """Read and check a set (structure, names, numbers, known ranges); errors name the file and entry."""
    path = set_path(name_or_path)
    if not path.is_file():
        raise InputError(f"parameter set {name_or_path!r}: {display(path)} not found "
                         f"(available: {', '.join(available_sets()) or 'none'})")
    where = display(path)
    doc = load_yaml(path, where)
    if not isinstance(doc, dict) or not isinstance(doc.get("params"), dict) or not doc["params"]:
        raise InputError(f"{where}: expected a mapping with a non-empty 'params' mapping of group.name: value")
    try:
        check_keys(doc, ("description", "params"))
    except InputError as e:
        raise InputError(f"{where}: {e}") from None
    problems, values = [], {}
    for name, value in doc["params"].items():
        if not isinstance(name, str) or not PARAM_NAME.fullmatch(name):
            problems.append(f"{short(name)}: expected a name group.name")
            continue
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
            problems.append(f"{name}: {short(value)} is not a finite number")
            continue
        rng = limit_for(name)
        if rng is not None and not rng[0] <= value <= rng[1]:
            problems.append(f"{name}: {value} is outside the plausible range {rng[0]:g}..{rng[1]:g}")
            continue
        values[name] = value
    if problems:
        more = f"; and {len(problems) - 5} more" if len(problems) > 5 else ""
        raise InputError(f"{where}: " + "; ".join(problems[:5]) + more)
    return ParamSet(path.stem, path, str(doc.get("description", "")), values)


def _toc_names(toc) -> list[str]:
    return [f"{g}.{n}" for g, names in toc.toc.items() for n in names]


def check_against_vehicle(pset: ParamSet, toc) -> None:
    """Raise InputError naming every entry of ``pset`` the vehicle's param TOC (cflib ``Toc``) refuses."""
    names = _toc_names(toc)
    problems = []
    for name, value in pset.values.items():
        element = toc.get_element(*name.split("."))
        if element is None:
            close = difflib.get_close_matches(name, names, n=1)
            hint = f" (did you mean {close[0]}?)" if close else ""
            problems.append(f"{name}: not a parameter on the vehicle{hint}")
            continue
        if element.access:  # cflib: RO_ACCESS = 1
            problems.append(f"{name}: read-only on the vehicle")
            continue
        type_name = _type_name(element.ctype)
        lo, hi = crtp.type_range(type_name)
        if crtp.is_integer_type(type_name) and value != int(value):
            problems.append(f"{name}: {value} is not an integer ({type_name})")
        elif not lo <= value <= hi:
            problems.append(f"{name}: {value} does not fit {type_name} ({lo:g}..{hi:g})")
    if problems:
        raise InputError(f"{display(pset.path)}: nothing written: " + "; ".join(problems))


def _type_name(ctype: str) -> str:
    """cflib's C type name (``uint8_t``, ``float``, ``FP16``) -> our type name."""
    return {"FP16": "fp16"}.get(ctype, ctype.removesuffix("_t"))


def vehicle_value(cf, name: str) -> float | None:
    """The value cflib last read for ``name`` (fetched at connect, updated by writes), or None."""
    group, short = name.split(".")
    text = cf.param.values.get(group, {}).get(short)
    return None if text is None else float(text)


def _same(a: float | None, b: float) -> bool:
    if a is None:
        return False
    as_float32 = struct.unpack("<f", struct.pack("<f", b))[0]
    return min(abs(a - b), abs(a - as_float32)) <= FLOAT_TOLERANCE * max(1.0, abs(b))


def write_param(cf, name: str, value: float, timeout: float = 2.0) -> float:
    """Write one parameter and wait for the vehicle's echo; returns the value it now holds."""
    group, short = name.split(".")
    done = threading.Event()
    got: list[str] = []

    def on_update(_name: str, text: str) -> None:
        got.append(text)
        done.set()

    cf.param.add_update_callback(group=group, name=short, cb=on_update)
    try:
        cf.param.set_value(name, value)
        if not done.wait(timeout):
            raise LinkError(f"no reply to writing {name} within {timeout:g} s")
    finally:
        cf.param.remove_update_callback(group=group, name=short, cb=on_update)
    return float(got[-1])


def push(cf, pset: ParamSet, timeout: float = 2.0) -> list[ParamChange]:
    """Check every entry against the vehicle, then write those that differ; returns what changed.

    ``cf`` is a fully connected cflib ``Crazyflie``. Raises InputError (nothing written)
    if an entry is refused, LinkError if a write is not confirmed.
    """
    check_against_vehicle(pset, cf.param.toc)
    changes = []
    for name, value in pset.values.items():
        before = vehicle_value(cf, name)
        if _same(before, value):
            continue
        now = write_param(cf, name, value, timeout)
        if not _same(now, value):
            raise LinkError(f"{name}: the vehicle holds {now:g} after writing {value:g}")
        changes.append(ParamChange(name, before, now))
    return changes


def pull(cf, names: list[str]) -> dict[str, float | None]:
    """The vehicle's values of ``names`` (None where the vehicle has no such parameter)."""
    return {n: vehicle_value(cf, n) for n in names}


def diff(cf, pset: ParamSet) -> list[tuple[str, float | None, float, bool]]:
    """(name, vehicle value, set value, equal) for every entry of ``pset``."""
    return [(n, vehicle_value(cf, n), v, _same(vehicle_value(cf, n), v)) for n, v in pset.values.items()]
