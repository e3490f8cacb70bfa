"""Candidate missing effects: fit each to the residual on the first part of a log, score it on the rest.

The candidates are the effects with a fit specification (:data:`sfdeploy.effects.EFFECTS`),
evaluated by the same classes through :class:`~sfdeploy.modelcheck.replay.Replay`, so a
fitted term means exactly what it means in the simulator. Each :class:`FitSpec` says which
parameters are free and how they are scaled; all fits are bounded nonlinear least squares
(``scipy.optimize.least_squares``) on block-averaged residuals, each channel weighted by
the base model's residual RMS on the training part (:func:`channel_scales`), so every residual
channel counts by how much of its own error a term removes.

The thrust coefficient k_f is a nuisance parameter of every candidate fit: each candidate is
fitted jointly with a scale on every rotor's thrust, and its statistics are against k_f alone
refitted on the same channels, so a term is credited only for what it explains beyond a
thrust-scale error (which otherwise a battery, motor or linear-thrust term absorbs).

For each candidate: the fitted parameters with 1-sigma uncertainty (from the Jacobian at the
solution), the training residual before and after, an F-test and the changes in AIC/BIC, and
the held-out error before and after. A candidate is *significant* when its F-test p-value
is below 0.01 divided by the number of candidates (Bonferroni), its BIC falls, its
held-out error falls by more than ln(n) per parameter (in weighted units), and the log
determines its parameters (:mod:`.identifiability`); candidates are ranked by that held-out
score, so between two terms that explain the same the simpler one wins. Combinations of
candidates: :mod:`.selection`.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
from scipy import optimize, special

from ..effects import EFFECTS, FitSpec, FitVehicle, VehicleScale, overlapping, validate_effects
from ..errors import InputError
from ..vehicle import VehicleModel
from . import CANDIDATES
from .identifiability import identifiability
from .replay import CHANNELS, GROUPS, Replay

ALPHA = 0.01
"""Family-wise significance level of the candidate tests."""

K_F = "k_f"
"""The base-model thrust coefficient, refitted as a scale on every rotor's thrust."""
K_F_LABEL = "k_f scale"
"""Its reported value: the factor on the file's k_f."""


def fit_spec(name: str, vehicle: VehicleModel | None = None) -> FitSpec:
    """The fit specification of a candidate effect (its :meth:`~sfdeploy.effects.Effect.fit_spec`) or of
    ``k_f`` for ``vehicle`` (its rotor spin directions, arm length and nominal battery voltage; default a
    Crazyflie-like X frame)."""
    if name == K_F:
        return FitSpec(K_F, (K_F_LABEL,), ("",), lambda v: np.array([(v.get("scale", 1.0) - 1.0) / 0.01]),
                       lambda u, v: {"scale": 1.0 + 0.01 * float(u[0])}, lambda v: np.array([v["scale"]]),
                       np.array([-50.0]), np.array([100.0]), {"scale": 1.0}, channels=(2,))
    spec = EFFECTS[name].fit_spec(FitVehicle.of(vehicle)) if name in EFFECTS else None
    if spec is None:
        raise InputError(f"effect {name!r}: not a candidate of the model check "
                         f"(candidates: {', '.join(CANDIDATES)}, or {K_F})")
    return spec


def recovery_error(spec: FitSpec, fitted: dict, true: dict) -> float:
    """How far fitted parameters are from the true ones, as a fraction, on what the data can identify.

    The identifiable variables (``spec.encode``: e.g. com_offset x and y, the three observable
    motor_asymmetry patterns) are grouped by parameter name; for each parameter with a nonzero true
    value, |fitted - true| / |true| (vector norms); for a parameter that is truly zero, its fitted
    size relative to the whole true vector. The result is the worst of these.
    """
    uf, ut = spec.encode(fitted), spec.encode(true)
    names = spec.variable_params
    total = float(np.linalg.norm(ut))
    worst = 0.0
    for name in dict.fromkeys(names):
        idx = [i for i, n in enumerate(names) if n == name]
        size = float(np.linalg.norm(ut[idx]))
        err = float(np.linalg.norm(uf[idx] - ut[idx]))
        worst = max(worst, err / (size if size > 0 else max(total, 1e-300)))
    return worst


# ---------------------------------------------------------------------------
# the fitting problem
# ---------------------------------------------------------------------------


@dataclass
class Split:
    """Block indices of the training (first part) and held-out (last part) data."""

    train: np.ndarray
    val: np.ndarray

    @staticmethod
    def of(replay: Replay, train_fraction: float) -> "Split":
        if not 0.2 <= train_fraction <= 0.9:
            raise InputError(f"`train_fraction` {train_fraction}: expected 0.2..0.9")
        n = len(replay._block_index)
        k = int(round(n * train_fraction))
        return Split(np.arange(k), np.arange(k, n))


def noise_levels(residual_blocks: np.ndarray) -> np.ndarray:
    """(6,) robust per-channel noise of block residuals: MAD of successive differences / sqrt 2."""
    d = np.diff(residual_blocks, axis=0)
    mad = np.median(np.abs(d - np.median(d, axis=0)), axis=0) * 1.4826 / np.sqrt(2)
    floor = 1e-9 * np.array([1, 1, 1, 1e-2, 1e-2, 1e-2])
    return np.maximum(mad, floor)


RESOLUTION = (1e-3, 1e-3)
"""Smallest linear (m/s^2) and angular (rad/s^2) acceleration error worth explaining: far below any
sensor's noise, far above float32 rounding (a noise-free simulated log is not a discovery)."""


def channel_scales(residual_blocks: np.ndarray, mass: float, inertia_diag: np.ndarray) -> np.ndarray:
    """(6,) the weight scale of each channel: the base model's residual RMS, at least the noise and
    the :data:`RESOLUTION` (as force and torque for this mass (kg) and inertia (kg m^2)).

    Weighting by the whole error rather than the noise alone keeps a channel that the model misses
    badly for other reasons (on real logs often the torque) from drowning the others; on a log
    whose residual is noise the two are the same.
    """
    rms = np.sqrt((residual_blocks ** 2).mean(axis=0))
    floor = np.concatenate((np.full(3, mass * RESOLUTION[0]), np.asarray(inertia_diag) * RESOLUTION[1]))
    return np.maximum(np.maximum(rms, noise_levels(residual_blocks)), floor)


@dataclass
class Term:
    """A term of the model being fitted: its spec and current parameter values."""

    spec: FitSpec
    values: dict
    free: bool = True


class Problem:
    """The model (base effects + terms) evaluated on a replay: block-averaged wrench and residuals."""

    def __init__(self, replay: Replay, split: Split, sigma: np.ndarray, base_effects: dict[str, dict],
                 k_f_scale: float = 1.0):
        self.replay = replay
        self.split = split
        self.sigma = sigma
        self.base_effects = dict(base_effects)
        self.k_f_scale = k_f_scale
        self.measured = replay.blocks(replay.measured)

    def predict(self, terms: list[Term]) -> np.ndarray:
        """(n_blocks, 6) predicted wrench with the base effects and ``terms``."""
        effects = dict(self.base_effects)
        k_f_scale = self.k_f_scale
        for term in terms:
            if term.spec.name == K_F:
                k_f_scale = term.values["scale"]
            else:
                effects[term.spec.name] = term.values
        return self.replay.blocks(self.replay.wrench(validate_effects(effects), k_f_scale))


@dataclass
class FitResult:
    """One fitted term (or joint fit): parameters, uncertainty, statistics, held-out errors.

    Statistics are against the fit's *null* (the model it extends: by default the k_f-refitted
    base model, see :func:`fit_terms`); ``n_params`` counts the parameters beyond the null's.
    """

    name: str
    params: dict  # effect name -> full parameter dict (K_F: {"scale": s})
    values: dict  # label -> (value, sigma, unit)
    n_params: int
    n_train: int
    n_val: int  # held-out values (blocks x 6 channels)
    rss_before: float
    rss_after: float
    f_stat: float
    p_value: float
    d_aic: float
    d_bic: float
    val_sse_before: float  # held-out, all six channels, weighted units
    val_sse_after: float
    group_rms_before: dict  # group -> held-out RMS in physical units
    group_rms_after: dict
    channels: tuple[int, ...]
    contribution: np.ndarray  # (n_blocks, 6) change of the predicted wrench against the null
    prediction: np.ndarray  # (n_blocks, 6) the predicted wrench
    heldout_sq: np.ndarray  # (n_val_blocks,) weighted squared residual per held-out block
    group_gain: dict  # group -> held-out sum of squares removed, in weighted units
    unidentified: dict = field(default_factory=dict)  # effect -> why its parameters are not determined
    n_free: int = 0  # free variables in the fit, the nuisance k_f included
    significant: bool = False
    summary: str = ""
    regime: str = ""

    @property
    def identifiable(self) -> bool:
        return not self.unidentified

    @property
    def val_reduction(self) -> float:
        """Held-out weighted error removed, in weighted units (sum of squares)."""
        return self.val_sse_before - self.val_sse_after

    @property
    def score(self) -> float:
        """Held-out error removed less a BIC-like price of ln(n) per parameter (n held-out values over
        all six channels): the ranking key, so a term with more parameters must explain more."""
        return self.val_reduction - self.n_params * price(self.n_val)

    @property
    def main_group(self) -> str:
        """The residual group where this term removes the most held-out error (in weighted units)."""
        mine = [g for g, ch in GROUPS.items() if set(ch) & set(self.channels)] or list(GROUPS)
        return max(mine, key=lambda g: self.group_gain[g])

    def reduction(self, group: str | None = None) -> float:
        """Fraction of the held-out RMS error of ``group`` (default: the main group) removed."""
        g = group or self.main_group
        before = self.group_rms_before[g]
        return 0.0 if before == 0 else 1.0 - self.group_rms_after[g] / before

    def effect_values(self) -> dict:
        """``values`` without the nuisance k_f (label -> (value, sigma, unit))."""
        return {k: v for k, v in self.values.items() if k != K_F_LABEL}

    def to_dict(self) -> dict:
        return {
            "name": self.name, "params": self.params,
            "fitted": {k: {"value": v, "sigma": s, "unit": u} for k, (v, s, u) in self.values.items()},
            "n_params": self.n_params, "n_train": self.n_train, "rss_train_before": self.rss_before,
            "rss_train_after": self.rss_after, "f_stat": self.f_stat, "p_value": self.p_value,
            "delta_aic": self.d_aic, "delta_bic": self.d_bic, "heldout_sse_before": self.val_sse_before,
            "heldout_sse_after": self.val_sse_after, "heldout_rms_before": self.group_rms_before,
            "heldout_rms_after": self.group_rms_after, "main_group": self.main_group,
            "heldout_reduction": self.reduction(), "heldout_score": self.score, "significant": self.significant,
            "identifiable": self.identifiable, "not_identifiable_because": self.unidentified,
            "summary": self.summary, "regime": self.regime,
        }


def price(n_val: int) -> float:
    """The held-out price of one parameter, weighted units: ln(n) for n held-out values (as BIC)."""
    return float(np.log(max(n_val, 2)))


def group_gain(before: np.ndarray, after: np.ndarray, sigma: np.ndarray) -> dict[str, float]:
    """Per group, the sum of squares (in weighted units) removed from ``before`` to ``after`` (n, 6)."""
    b, a = (before / sigma) ** 2, (after / sigma) ** 2
    return {g: float(b[:, list(ch)].sum() - a[:, list(ch)].sum()) for g, ch in GROUPS.items()}


def group_rms(residual: np.ndarray) -> dict[str, float]:
    """RMS per residual group of (n, 6) residuals, physical units (N or N m, norm over the group's axes)."""
    return {g: float(np.sqrt((residual[:, list(ch)] ** 2).sum(-1).mean())) if len(residual) else 0.0
            for g, ch in GROUPS.items()}


def fit_terms(problem: Problem, terms: list[Term], name: str | None = None, n_tests: int = 1,
              null: FitResult | None = None, channels: tuple[int, ...] | None = None) -> FitResult:
    """Fit the free terms jointly on the training blocks (on ``channels``, default those they change).

    Statistics (F-test, AIC/BIC on the training part; held-out error over all six channels) are
    against ``null``, a fit of a smaller model (default: the fixed terms alone, no parameters).
    """
    free = [t for t in terms if t.free]
    tr, va = problem.split.train, problem.split.val
    fixed_pred = problem.predict([t for t in terms if not t.free])
    null_pred = null.prediction if null is not None else fixed_pred
    null_free = null.n_free if null is not None else 0
    channels = channels or _channels(problem, terms, fixed_pred)
    ch = list(channels)
    w = 1.0 / problem.sigma[ch]

    def unpack(u: np.ndarray) -> list[Term]:
        out, i = [], 0
        for t in terms:
            if t.free:
                out.append(Term(t.spec, t.spec.decode(u[i:i + t.spec.size], t.values)))
                i += t.spec.size
            else:
                out.append(t)
        return out

    def residual(u: np.ndarray, idx: np.ndarray) -> np.ndarray:
        pred = problem.predict(unpack(u))
        return ((problem.measured[idx][:, ch] - pred[idx][:, ch]) * w).ravel()

    lower = np.concatenate([t.spec.lower for t in free])
    upper = np.concatenate([t.spec.upper for t in free])
    u0 = np.clip(np.concatenate([t.spec.encode(t.values) for t in free]), lower, upper)
    starts = [u0]
    grids = [t for t in free if t.spec.start_grid]
    if len(grids) == 1:  # a nonlinear term: also start from its grid, the others where they are
        k = sum(t.spec.size for t in free[:free.index(grids[0])])
        for g in grids[0].spec.start_grid:
            s0 = u0.copy()
            s0[k:k + g.size] = g
            starts.append(np.clip(s0, lower, upper))
    starts = [_gauss_newton_step(residual, s, tr, lower, upper) for s in starts]
    costs = [float((residual(s, tr) ** 2).sum()) for s in starts]
    u_start = starts[int(np.argmin(costs))]
    sol = optimize.least_squares(residual, u_start, bounds=(lower, upper), args=(tr,), x_scale=1.0,
                                 diff_step=1e-4, max_nfev=60 * (len(u0) + 1))
    # a variable pressed against a bound sits there (not a rounding-noise distance inside it)
    near = 1e-5 * (upper - lower)
    at_lower, at_upper = sol.x - lower < near, upper - sol.x < near
    u = np.where(at_lower, lower, np.where(at_upper, upper, sol.x))
    fitted = unpack(u)
    pred = problem.predict(fitted)
    r_before = ((problem.measured - null_pred)[:, ch] * w)
    r_after = ((problem.measured - pred)[:, ch] * w)
    n = len(tr) * len(ch)
    p_total = int(u.size)
    p = max(p_total - null_free, 1)
    rss0 = float((r_before[tr] ** 2).sum())
    rss1 = float((r_after[tr] ** 2).sum())
    dof = max(n - p_total, 1)
    f_stat = max(rss0 - rss1, 0.0) / p / max(rss1 / dof, 1e-300)
    p_value = float(special.fdtrc(p, dof, f_stat))  # F-distribution survival function
    d_aic = n * np.log(max(rss1, 1e-300) / max(rss0, 1e-300)) + 2 * p
    d_bic = n * np.log(max(rss1, 1e-300) / max(rss0, 1e-300)) + p * np.log(n)
    # uncertainty: covariance of u from the Jacobian at the reported solution (not the solver's own,
    # which zeroes the column of a variable on an active bound on some CPUs and not on others)
    J = _jacobian(residual, u, tr, upper, 1e-4 * np.maximum(1.0, np.abs(u)))
    cov_u = np.linalg.pinv(J.T @ J) * rss1 / dof
    values = _reported(fitted, free, u, cov_u)
    all_before = (problem.measured - null_pred)[va] / problem.sigma
    all_after = (problem.measured - pred)[va] / problem.sigma
    params = {t.spec.name: t.values for t in fitted if t.free}
    unidentified = identifiability(free, [f for f in fitted if f.free], values, J, at_lower | at_upper,
                                   VehicleScale.of(problem.replay.vehicle))
    res = FitResult(
        name=name or "+".join(t.spec.name for t in free if t.spec.name != K_F) or K_F, params=params,
        values=values, n_params=p, n_train=n, n_val=len(va) * len(CHANNELS),
        rss_before=rss0, rss_after=rss1, f_stat=float(f_stat), p_value=p_value, d_aic=float(d_aic),
        d_bic=float(d_bic), val_sse_before=float((all_before ** 2).sum()), val_sse_after=float((all_after ** 2).sum()),
        group_rms_before=group_rms((problem.measured - null_pred)[va]),
        group_rms_after=group_rms((problem.measured - pred)[va]), channels=channels,
        contribution=pred - null_pred, prediction=pred, heldout_sq=(all_after ** 2).sum(-1),
        group_gain=group_gain((problem.measured - null_pred)[va], (problem.measured - pred)[va], problem.sigma),
        unidentified=unidentified, n_free=p_total)
    res.significant = bool(p_value < ALPHA / max(n_tests, 1) and d_bic < 0 and res.score > 0 and res.identifiable)
    effects = [t.spec.name for t in free if t.spec.name in EFFECTS]
    if len(effects) == 1:
        cls = EFFECTS[effects[0]]
        res.summary, res.regime = cls.summary, cls.regime
    return res


def _channels(problem: Problem, terms: list[Term], base_pred: np.ndarray) -> tuple[int, ...]:
    """The channels the free terms are fitted on: each term's own (``FitSpec.channels``) or those its
    parameters change (probed with a unit step of every free variable, against ``base_pred``, the
    prediction with the fixed terms alone)."""
    out: set[int] = set()
    for i, t in enumerate(terms):
        if not t.free:
            continue
        if t.spec.channels is not None:
            out.update(t.spec.channels)
            continue
        u = t.spec.encode(t.values)
        step = np.where(u + 1.0 <= t.spec.upper, 1.0, -1.0)
        stepped = Term(t.spec, t.spec.decode(u + step, t.values))
        probe = [stepped if j == i else other for j, other in enumerate(terms) if j == i or not other.free]
        changed = np.abs(problem.predict(probe) - base_pred).max(axis=0) > 1e-3 * problem.sigma
        out.update(int(c) for c in np.flatnonzero(changed))
    return tuple(sorted(out)) or tuple(range(len(CHANNELS)))


def _gauss_newton_step(residual: Callable, u: np.ndarray, idx: np.ndarray, lower: np.ndarray,
                       upper: np.ndarray, h: float = 1e-3) -> np.ndarray:
    """One unconstrained Gauss-Newton step from u (exact for a term linear in its parameters), then
    kept strictly inside the bounds, where the bounded solver starts best."""
    r0 = residual(u, idx)
    delta = np.linalg.lstsq(_jacobian(residual, u, idx, upper, np.full(u.size, h)), -r0, rcond=None)[0]
    margin = 1e-6 * (upper - lower)
    return np.clip(u + delta, lower + margin, upper - margin)


def _jacobian(residual: Callable, u: np.ndarray, idx: np.ndarray, upper: np.ndarray,
              h: np.ndarray) -> np.ndarray:
    """Forward-difference Jacobian of ``residual(u, idx)`` with steps ``h`` (in u), stepping down for a
    variable that a step up would take past its upper bound (so a variable on a bound is probed inside)."""
    r0 = residual(u, idx)
    J = np.empty((r0.size, u.size))
    for j in range(u.size):
        step = h[j] if u[j] + h[j] <= upper[j] else -h[j]
        du = np.zeros_like(u)
        du[j] = step
        J[:, j] = (residual(u + du, idx) - r0) / step
    return J


def _prefix(spec: FitSpec, free: list[Term]) -> str:
    """Reported labels name their effect when several effects are fitted together (k_f's label is unique)."""
    effects = [t for t in free if t.spec.name != K_F]
    return "" if spec.name == K_F or len(effects) <= 1 else f"{spec.name}."


def _reported(fitted: list[Term], free: list[Term], u: np.ndarray, cov_u: np.ndarray) -> dict:
    """label -> (value, sigma, unit), sigma by the delta method through each spec's report()."""
    out = {}
    i = 0
    fitted_free = [f for f in fitted if f.free]
    for t, f in zip(free, fitted_free):
        k = t.spec.size
        ui = u[i:i + k]
        cov = cov_u[i:i + k, i:i + k]
        v0 = t.spec.report(f.values)
        jac = np.zeros((len(v0), k))
        for j in range(k):
            h = 1e-4 * max(1.0, abs(ui[j]))
            up = ui.copy()
            up[j] += h
            jac[:, j] = (t.spec.report(t.spec.decode(up, t.values)) - v0) / h
        sig = np.sqrt(np.maximum(np.diag(jac @ cov @ jac.T), 0.0))
        prefix = _prefix(t.spec, free)
        for label, unit, val, s in zip(t.spec.labels, t.spec.units, v0, sig):
            out[prefix + label] = (float(val), float(s), unit)
        i += k
    return out


# ---------------------------------------------------------------------------
# ranking
# ---------------------------------------------------------------------------


@dataclass
class Ranking:
    """Every candidate's fit (each jointly with k_f, against k_f alone), best first, and the ones that
    could not be tried (with the reason)."""

    results: list[FitResult]
    skipped: dict[str, str]

    @property
    def significant(self) -> list[FitResult]:
        return [r for r in self.results if r.significant]

    @property
    def top(self) -> FitResult | None:
        sig = self.significant
        return sig[0] if sig else None

    def rivals(self, result: FitResult, within: float = 0.02) -> list[FitResult]:
        """Other significant candidates whose held-out score is within ``within`` (a fraction) of
        ``result``'s: this log cannot tell them apart well."""
        return [r for r in self.significant if r is not result and r.score >= (1 - within) * result.score]

    def best_for(self, group: str) -> FitResult | None:
        """The significant candidate that removes the most held-out error of ``group``."""
        def gain(r: FitResult) -> float:
            return r.group_gain[group] - r.n_params * price(r.n_val)

        sig = [r for r in self.significant if gain(r) > 0]
        return max(sig, key=gain) if sig else None


def start_values(spec: FitSpec, replay: Replay) -> dict:
    """Where a candidate's fit starts: its neutral parameters, updated by the spec's ``start`` (battery_sag:
    exponent 1, where the neutral exponent 0 is a flat spot of nothing to fit)."""
    return {**spec.neutral, **(spec.start or {})}


def k_f_term(scale: float = 1.0) -> Term:
    """The thrust-coefficient nuisance: a free scale on every rotor's thrust."""
    return Term(fit_spec(K_F), {"scale": scale})


def fit_k_f(problem: Problem, channels: tuple[int, ...] | None = None) -> FitResult:
    """k_f alone (on its own channel, the vertical force, or on ``channels``) against the file's value."""
    return fit_terms(problem, [k_f_term()], name=K_F, channels=channels)


def eligible(problem: Problem, candidates: tuple[str, ...] = CANDIDATES) -> tuple[list[FitSpec], dict[str, str]]:
    """The specs of the candidates this log can test, and why the others cannot be tried."""
    replay = problem.replay
    skipped: dict[str, str] = {}
    todo = []
    for name in candidates:
        if name in problem.base_effects:
            skipped[name] = "already in the model"
            continue
        if (other := overlapping(name, problem.base_effects)) is not None:
            skipped[name] = f"{other} is in the model, and one of the two includes the other"
            continue
        spec = fit_spec(name, replay.vehicle)
        if spec.needs_motors and replay.inputs != "motors":
            skipped[name] = "rotor speeds are measured (a command delay does not change them)"
            continue
        if (why := EFFECTS[name].not_fittable(replay)) is not None:
            skipped[name] = why
            continue
        todo.append(spec)
    return todo, skipped


def rank_candidates(problem: Problem, reference: FitResult, candidates: tuple[str, ...] = CANDIDATES,
                    progress: Callable[[str], None] | None = None) -> Ranking:
    """Fit every candidate alone (not already in the model) jointly with the nuisance k_f, starting from
    ``reference`` (k_f alone), and rank by held-out error removed beyond a refitted k_f.

    Each candidate's null is k_f alone fitted on the same channels, so a candidate is credited only
    for what it explains beyond the thrust scale."""
    todo, skipped = eligible(problem, candidates)
    scale = reference.params[K_F]["scale"]
    nulls: dict[tuple[int, ...], FitResult] = {}
    base = problem.predict([])
    results = []
    for spec in todo:
        if progress is not None:
            progress(spec.name)
        terms = [Term(spec, start_values(spec, problem.replay)), k_f_term(scale)]
        channels = _channels(problem, terms, base)
        if channels not in nulls:
            nulls[channels] = fit_k_f(problem, channels)
        results.append(fit_terms(problem, terms, name=spec.name, n_tests=len(todo), null=nulls[channels],
                                 channels=channels))
    results.sort(key=lambda r: (not r.significant, -r.score))
    return Ranking(results, skipped)
