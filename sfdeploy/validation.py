"""Typed, bounded fields of parsed files (vehicle models, policy metadata): each error names the field.

A number is an int or float that is finite (``true``/``false`` and strings are not numbers);
an integer is an int (not a bool); every value has a plausible range. Unknown keys are refused
with the closest known one as a hint.
"""

from __future__ import annotations

import difflib
import math
import reprlib
from collections.abc import Iterable

from .errors import InputError


def is_number(x: object) -> bool:
    """A finite int or float, not a bool."""
    return not isinstance(x, bool) and isinstance(x, (int, float)) and math.isfinite(x)


def number(d: dict, key: str, lo: float, hi: float, unit: str, prefix: str = "") -> float:
    """``d[key]`` as a float in ``lo..hi`` (``unit`` names it in errors)."""
    name = prefix + key
    if key not in d:
        raise InputError(f"{name}: missing (expected a number in {unit})")
    return bounded(d[key], lo, hi, unit, name)


def bounded(v: object, lo: float, hi: float, unit: str, name: str) -> float:
    """``v`` as a float in ``lo..hi``; errors name ``name``."""
    if not is_number(v):
        raise InputError(f"{name}: expected a number in {unit}, got {short(v)}")
    if not lo <= v <= hi:
        raise InputError(f"{name}: {v} {unit} is outside the plausible range {lo}..{hi} {unit}")
    return float(v)


def integer(d: dict, key: str, lo: int, hi: int, prefix: str = "", default: int | None = None) -> int:
    """``d[key]`` as an int in ``lo..hi`` (``default`` when absent, if given)."""
    name = prefix + key
    if key not in d:
        if default is None:
            raise InputError(f"{name}: missing (expected an integer in {lo}..{hi})")
        return default
    return bounded_int(d[key], lo, hi, name)


def bounded_int(v: object, lo: int, hi: int, name: str) -> int:
    """``v`` as an int (not a bool) in ``lo..hi``; errors name ``name``."""
    if isinstance(v, bool) or not isinstance(v, int):
        raise InputError(f"{name}: expected an integer in {lo}..{hi}, got {short(v)}")
    if not lo <= v <= hi:
        raise InputError(f"{name}: {v} is outside {lo}..{hi}")
    return v


def vector(d: dict, key: str, n: int, lo: float, hi: float, unit: str, prefix: str = "") -> tuple[float, ...]:
    """``d[key]`` as a list of ``n`` numbers each in ``lo..hi``."""
    name = prefix + key
    if key not in d:
        raise InputError(f"{name}: missing (expected a list of {n} numbers in {unit})")
    v = d[key]
    if not isinstance(v, list) or len(v) != n:
        raise InputError(f"{name}: expected a list of {n} numbers in {unit}, got {short(v)}")
    return tuple(bounded(x, lo, hi, unit, f"{name}[{i}]") for i, x in enumerate(v))


def mapping(v: object, name: str, what: str = "a mapping") -> dict:
    """``v`` if it is a dict with string keys."""
    if not isinstance(v, dict) or not all(isinstance(k, str) for k in v):
        raise InputError(f"{name}: expected {what}, got {short(v)}")
    return v


def check_keys(d: dict, known: Iterable[str], prefix: str = "") -> None:
    """Refuse a key of ``d`` outside ``known``, suggesting the closest known key."""
    known = sorted(known)
    for key in d:
        if key not in known:
            close = difflib.get_close_matches(str(key), known, n=1)
            hint = f"did you mean {close[0]}?" if close else f"known: {', '.join(known)}"
            raise InputError(f"{prefix}{shown_name(key)}: unknown field ({hint})")


def text(v: object, name: str, max_len: int = 200) -> str:
    """``v`` as a non-empty printable string of at most ``max_len`` characters (names shown in messages)."""
    if not isinstance(v, str) or not v or len(v) > max_len or not v.isprintable():
        raise InputError(f"{name}: expected a non-empty printable string of at most {max_len} characters, "
                         f"got {short(v)}")
    return v


def shown_name(key: object) -> str:
    """A key as it appears in a message: as is when it is a short printable string, else its short repr."""
    return key if isinstance(key, str) and key.isprintable() and 0 < len(key) <= 60 else short(key)


REPR_LIMITS = reprlib.Repr()
REPR_LIMITS.maxlevel, REPR_LIMITS.maxlist, REPR_LIMITS.maxdict, REPR_LIMITS.maxstring, REPR_LIMITS.maxother = 2, 4, 4, 40, 40


def short(v: object) -> str:
    """A short repr of ``v`` (bounded in depth and length: errors stay one short line)."""
    return REPR_LIMITS.repr(v)
