"""Is a fitted term determined by the log? Why a candidate is "not identifiable from this log".

A fit that lowers the residual is not yet a finding: its parameters must be pinned down by the
data and mean what the effect says. A term of a fit is *not identifiable* when

- a free variable sits on a bound that is not its neutral value (the optimum lies outside what the
  parameter may be; a drag coefficient at its lower bound 0 is a part of the term measured absent);
- its Jacobian columns are nearly a combination of the others' (variance inflation above
  :data:`MAX_INFLATION`: it trades against another term, typically the thrust coefficient);
- a parameter's uncertainty is comparable to its size (1 sigma above half of |value - neutral|)
  and also large against the parameter's plausible range (above :data:`RANGE_FRACTION` of it), so
  a parameter measured to be about zero (a c_z of linear drag in a level flight) still counts as
  determined;
- a parameter (not at its neutral value) lies outside the physically plausible range its effect
  documents (:class:`sfdeploy.effects.Plausible`).

Such a candidate is never significant and never the top; the page prints the reason.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from ..effects import EFFECTS, VehicleScale

if TYPE_CHECKING:
    from .candidates import Term

MAX_INFLATION = 1e4
"""Largest variance inflation factor (1 / (1 - R^2) of a term's Jacobian column on the other columns)."""
RANGE_FRACTION = 0.1
"""A 1-sigma uncertainty above this fraction of the plausible range leaves a parameter undetermined."""


def _inflation(J: np.ndarray) -> np.ndarray:
    """(p,) variance inflation factor of every column of J (inf for an exactly dependent column)."""
    norms = np.linalg.norm(J, axis=0)
    out = np.full(J.shape[1], np.inf)
    ok = norms > 0
    if not ok.any():
        return out
    Jn = J[:, ok] / norms[ok]
    C = Jn.T @ Jn
    if np.linalg.cond(C) > 1e14:
        return out
    out[ok] = np.diag(np.linalg.inv(C))
    return out


def _base_key(label: str) -> str:
    """``rotor_drag.k_d`` -> ``k_d``; ``scale[2]`` -> ``scale``."""
    return label.rsplit(".", 1)[-1].split("[")[0]


def identifiability(free: list[Term], fitted: list[Term], values: dict, J: np.ndarray, at_bound: np.ndarray,
                    scale: VehicleScale) -> dict[str, str]:
    """``{effect: why}`` for every fitted effect (not k_f) whose parameters the log does not determine.

    free / fitted: the free terms before and after the fit (same order); values: label -> (value,
    sigma, unit) as reported; J: residual Jacobian in the free variables u; at_bound: (p,) bool.
    """
    vif = _inflation(np.asarray(J))
    out: dict[str, str] = {}
    i = 0
    for t, f in zip(free, fitted):
        k = t.spec.size
        sl = slice(i, i + k)
        i += k
        name = t.spec.name
        if name not in EFFECTS:
            continue
        labels = [lb for lb in values if lb == name or lb.startswith(f"{name}.") or "." not in lb]
        labels = [lb for lb in labels if _base_key(lb) in EFFECTS[name].params]
        reasons: list[str] = []
        pressed = at_bound[sl] & ~np.isclose(f.spec.encode(f.values), t.spec.encode(t.spec.neutral))
        if pressed.any():
            keyed = k == len(t.spec.labels)
            which = [t.spec.labels[j] for j in range(k) if pressed[j]] if keyed else []
            reasons.append(", ".join(f"{lb} = {values[_label(labels, lb)][0]:.3g} on its bound" for lb in which)
                           or "a parameter on its bound")
        worst = float(np.max(vif[sl]))
        if worst > MAX_INFLATION:
            reasons.append("near-singular Jacobian (it trades against the other terms: variance inflation "
                           + ("inf" if not np.isfinite(worst) else f"{worst:.2g}") + ")")
        neutral = dict(zip(t.spec.labels, t.spec.report(t.spec.neutral)))
        groups: dict[str, list[str]] = {}
        for lb in labels:
            groups.setdefault(_base_key(lb), []).append(lb)
        params = EFFECTS[name].params
        for key, lbs in groups.items():
            x = np.array([values[lb][0] for lb in lbs])
            s = np.array([values[lb][1] for lb in lbs])
            x0 = np.array([neutral.get(lb.rsplit(".", 1)[-1], 0.0) for lb in lbs])
            size, smax = float(np.max(np.abs(x - x0))), float(np.max(s))
            plaus = params[key].plausible
            width = None if plaus is None else (plaus.hi - plaus.lo) * getattr(scale, plaus.per)
            if smax > 0.5 * size and (width is None or smax > RANGE_FRACTION * width):
                unit = f" {values[lbs[0]][2]}" if values[lbs[0]][2] else ""
                shown = "/".join(f"{v:.3g}" for v in x)
                reasons.append(f"{key} = {shown} ± {smax:.2g}{unit}")
        # a parameter at its neutral value is a part of the term measured absent, not an implausible one
        off = dict(zip(t.spec.labels, t.spec.report(t.spec.neutral)))
        fitted_keys = {key: f.values[key] for key, lbs in groups.items()
                       if not all(np.isclose(values[lb][0], off.get(lb.rsplit(".", 1)[-1], np.nan)) for lb in lbs)}
        reasons += EFFECTS[name].implausible(fitted_keys, scale)
        if reasons:
            out[name] = "; ".join(reasons)
    return out


def _label(labels: list[str], spec_label: str) -> str:
    """The reported label (maybe prefixed with the effect's name) of a spec label."""
    return next(lb for lb in labels if lb == spec_label or lb.endswith(f".{spec_label}"))
