"""How the model check fits an effect: :class:`FitSpec` (free variables, bounds, start points) and
:func:`keyed`, the spec of an effect whose free variables are some of its parameters, scaled."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class FitVehicle:
    """What a fit specification may depend on: the rotors' spin directions (+1 counter-clockwise seen
    from above), the arm length (m) and the nominal battery voltage (V); defaults: a Crazyflie-like X."""

    rotor_directions: tuple[int, ...] = (-1, 1, -1, 1)
    arm_length: float = 1.0
    battery_nominal: float = 4.0

    @staticmethod
    def of(vehicle) -> "FitVehicle":
        """Of a :class:`~sfdeploy.vehicle.VehicleModel`, or the defaults for None."""
        if vehicle is None:
            return FitVehicle()
        return FitVehicle(tuple(vehicle.rotor_directions), vehicle.arm_length, vehicle.battery_nominal)


@dataclass(frozen=True)
class FitSpec:
    """How one term is fitted: ``encode`` maps its parameter dict to free variables u (order one),
    ``decode`` maps u back (keeping the fixed parameters); ``labels``/``units`` name the reported
    values that ``report`` computes from the parameter dict."""

    name: str
    labels: tuple[str, ...]
    units: tuple[str, ...]
    encode: Callable[[dict], np.ndarray]
    decode: Callable[[np.ndarray, dict], dict]
    report: Callable[[dict], np.ndarray]
    lower: np.ndarray
    upper: np.ndarray
    neutral: dict  # parameters under which the term has no effect
    start_grid: tuple[np.ndarray, ...] = ()  # extra start points (nonlinear terms)
    needs_motors: bool = False
    channels: tuple[int, ...] | None = None  # fit on these channels only (default: those it changes)
    start: dict | None = None  # where a fit starts (default: neutral), for a term flat at its neutral values
    variables_of: tuple[str, ...] | None = None  # the parameter each free variable measures (default: the labels')

    @property
    def size(self) -> int:
        return len(self.lower)

    @property
    def variable_params(self) -> tuple[str, ...]:
        """The parameter name each free variable of u belongs to."""
        return self.variables_of or tuple(label.split("[")[0] for label in self.labels)


def keyed(effect, keys: tuple[tuple[str, int | None], ...], scales: tuple[float, ...], fixed: dict | None = None,
          neutral: dict | None = None, grid: tuple[np.ndarray, ...] = (), needs_motors: bool = False,
          start: dict | None = None) -> FitSpec:
    """The spec of ``effect`` (an :class:`~sfdeploy.effects.Effect` class) whose free variables are
    parameters (``(key, None)``) or vector elements (``(key, index)``) divided by ``scales``; ``fixed``
    parameters stay as given, ``neutral`` ones switch the term off, ``grid`` adds start points (in the
    parameters' units), ``start`` overrides where a fit starts."""
    name, params = effect.name, effect.params
    scales_a = np.asarray(scales, dtype=float)
    defaults = {k: (list(p.default) if p.size > 1 else p.default) for k, p in params.items()}
    base = {**defaults, **(fixed or {})}

    def get(values: dict, key: str, idx: int | None) -> float:
        v = values.get(key, base[key])
        return float(v if idx is None else v[idx])

    def encode(values: dict) -> np.ndarray:
        return np.array([get(values, k, i) for k, i in keys]) / scales_a

    def decode(u: np.ndarray, values: dict) -> dict:
        merged = {**base, **values, **(fixed or {})}  # fixed parameters stay fixed
        out = {k: (list(v) if isinstance(v, (list, tuple)) else v) for k, v in merged.items()}
        for (k, i), x in zip(keys, np.asarray(u) * scales_a):
            if i is None:
                out[k] = float(x)
            else:
                out[k][i] = float(x)
        return out

    lower = np.array([params[k].lo for k, _ in keys]) / scales_a
    upper = np.array([params[k].hi for k, _ in keys]) / scales_a
    labels = tuple(k if i is None else f"{k}[{i}]" for k, i in keys)
    units = tuple(params[k].unit for k, _ in keys)
    return FitSpec(name, labels, units, encode, decode, lambda values: encode(values) * scales_a, lower, upper,
                   {**base, **(neutral or {})}, tuple(np.asarray(g) / scales_a for g in grid), needs_motors,
                   start=start)
