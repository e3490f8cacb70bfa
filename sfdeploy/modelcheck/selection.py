"""The best set of effects: forward selection with joint refits, backward elimination and swaps.

Effects overlap: a lumped term (linear drag with c_xy and c_z) explains a part of two residual
channels that two physical terms (rotor drag, induced inflow) explain wholly, and a term with a
uniform thrust factor absorbs a thrust-coefficient error. Fitting one candidate at a time and
adding the top one each round then ends in the wrong physics. :func:`best_set` searches over
combinations instead:

- every set is fitted jointly (all members' parameters and the nuisance k_f together, on the
  channels any of them changes) on the training part, and scored on the held-out part: the
  weighted held-out error removed against the k_f-refitted base model, less ln(n) per parameter
  (:func:`~sfdeploy.modelcheck.candidates.price`, the BIC price; n = held-out values);
- *forward*: from the empty set, add the candidate that raises the score most, if the joint fit
  determines every member (:mod:`.identifiability`) and the new member passes its partial F-test
  (p below 0.01 / number of candidates) on the training part;
- *backward*: after each addition, drop any member whose removal (with a joint refit) does not
  lower the score — this is what removes a lumped term once the physical ones are in;
- *swap*: replace a member by a candidate outside the set when that scores better; then
  forward and backward again, until nothing changes;
- *physical first*: a lumped effect (``Effect.lumped``: linear drag, one coefficient per direction
  for everything proportional to velocity) overlaps the physical ones and can explain a part of
  two channels as well as two physical terms explain them wholly. The search runs over the
  physical effects alone and over all of them, and keeps the physical set unless the other one
  scores better by more than one standard error (a near tie goes to the physics).

The search is greedy (a few dozen joint fits, not the 2^n subsets of n candidates) rather than a sparse
regression over a linearised library, because several terms are nonlinear (ground effect,
battery sag, latency) and each member must come out with a physical, determined value.

Rival sets: every admissible set the search fitted whose score is within noise of the chosen
one (two standard errors of the held-out score difference, from ten contiguous chunks of the
held-out part), supersets of the chosen set left out (a member more that explains nothing).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from ..effects import EFFECTS, overlapping
from .candidates import ALPHA, K_F, FitResult, FitSpec, Problem, Term, fit_terms, group_gain, group_rms, k_f_term, \
    price, start_values
from .replay import GROUPS

MAX_MEMBERS = 5
"""Largest set the search builds."""
CHUNKS = 10
"""Contiguous chunks of the held-out part for the noise of a score difference."""


@dataclass
class SetFit:
    """One set of effects fitted jointly with k_f, and its held-out score against the k_f-refitted base."""

    members: tuple[str, ...]
    fit: FitResult
    score: float
    admissible: bool  # every member determined, each one's addition significant

    @property
    def n_params(self) -> int:
        return self.fit.n_free - 1  # the nuisance k_f is in the reference too


@dataclass
class MemberShare:
    """What one member of the chosen set explains: the held-out RMS of a residual group without the
    member (the others refitted) and with it (N or N m)."""

    effect: str
    group: str
    without: float
    with_it: float
    contribution: np.ndarray  # (n_blocks, 6) the joint fit's wrench less the one without the member

    @property
    def reduction(self) -> float:
        return 0.0 if self.without == 0 else 1.0 - self.with_it / self.without


@dataclass
class Selection:
    """The chosen set, every set the search fitted, and the reference (k_f alone)."""

    chosen: SetFit
    tried: list[SetFit]
    reference: FitResult
    shares: list[MemberShare]
    heldout_base: dict  # group -> held-out RMS of the file's model (N or N m)
    heldout_reference: dict  # the same with k_f refitted
    heldout_chosen: dict  # the same with the chosen set

    def rivals(self) -> list[tuple[SetFit, float]]:
        """(set, standard error of its score difference) for every admissible set within two standard
        errors of the chosen one's score, supersets of the chosen set left out."""
        best = self.chosen
        out = []
        for s in self.tried:
            if s is best or not s.admissible or set(best.members) < set(s.members):
                continue
            se = score_noise(best.fit.heldout_sq, s.fit.heldout_sq)
            if best.score - s.score <= 2 * se:
                out.append((s, se))
        return sorted(out, key=lambda x: -x[0].score)

    def to_dict(self) -> dict:
        c = self.chosen
        return {
            "effects": list(c.members), "score": c.score, "n_params": c.n_params,
            "params": {n: c.fit.params[n] for n in c.members},
            "k_f_scale": c.fit.params[K_F]["scale"],
            "fitted": {k: {"value": v, "sigma": s, "unit": u} for k, (v, s, u) in c.fit.values.items()},
            "explains": [{"effect": m.effect, "group": m.group, "heldout_rms_without": m.without,
                          "heldout_rms_with": m.with_it, "reduction": m.reduction} for m in self.shares],
            "heldout_rms_base": self.heldout_base, "heldout_rms_k_f_refitted": self.heldout_reference,
            "heldout_rms_set": self.heldout_chosen,
            "rivals": [{"effects": list(s.members), "score": s.score, "score_se": se} for s, se in self.rivals()],
            "tried": [{"effects": list(s.members), "score": s.score, "admissible": s.admissible,
                       "not_identifiable_because": s.fit.unidentified} for s in self.tried],
        }


def score_noise(a: np.ndarray, b: np.ndarray, chunks: int = CHUNKS) -> float:
    """Standard error of sum(a - b) (per-block held-out squared errors of two models), from the
    spread of its sums over contiguous chunks (the blocks' errors are correlated in time)."""
    d = np.asarray(a) - np.asarray(b)
    k = min(chunks, len(d))
    if k < 2:
        return 0.0
    sums = np.array([c.sum() for c in np.array_split(d, k)])
    return float(np.sqrt(k * sums.var(ddof=1)))


def best_set(problem: Problem, reference: FitResult, singles: list[FitResult], specs: dict[str, FitSpec],
             progress: Callable[[str], None] | None = None) -> Selection:
    """Search the best set of ``specs`` (the candidates this log can test) as the module describes.

    reference: k_f alone (the model every set extends); singles: each candidate fitted alone with k_f
    (:func:`~sfdeploy.modelcheck.candidates.rank_candidates`), the search's first step.
    """
    n_tests = max(len(specs), 1)
    per_param = price(reference.n_val)
    empty = SetFit((), reference, 0.0, True)
    tried: dict[frozenset, SetFit] = {frozenset(): empty}
    known = {r.name: r for r in singles}

    def score(fit: FitResult) -> float:
        return reference.val_sse_after - fit.val_sse_after - (fit.n_free - 1) * per_param

    def evaluate(members: tuple[str, ...], grown_from: SetFit | None) -> SetFit:
        key = frozenset(members)
        if key in tried:
            return tried[key]
        if len(members) == 1 and members[0] in known:
            fit = known[members[0]]
            s = SetFit(members, fit, score(fit), fit.significant)
            tried[key] = s
            return s
        if progress is not None:
            progress(" + ".join(members))
        source = grown_from.fit if grown_from is not None else reference
        terms = []
        for name in members:  # start where the set it grew from (or the member's own fit) left it
            if name in source.params:
                values = source.params[name]
            elif name in known:
                values = known[name].params[name]
            else:
                values = start_values(specs[name], problem.replay)
            terms.append(Term(specs[name], dict(values)))
        terms.append(k_f_term(source.params[K_F]["scale"]))
        null = grown_from.fit if grown_from is not None and set(grown_from.members) < set(members) else reference
        fit = fit_terms(problem, terms, name=" + ".join(members), n_tests=n_tests, null=null)
        new_ok = True
        if null is not reference or len(members) > 1:
            # the added members must pass their partial F-test against the set they extend
            new_ok = fit.p_value < ALPHA / n_tests
        s = SetFit(members, fit, score(fit), fit.identifiable and new_ok)
        tried[key] = s
        return s

    def forward(current: SetFit, allowed: set[str]) -> SetFit | None:
        best = None
        for name in specs:
            if name in current.members or name not in allowed or overlapping(name, current.members):
                continue
            s = evaluate(current.members + (name,), current)
            if s.admissible and s.score > current.score and (best is None or s.score > best.score):
                best = s
        return best

    def backward(current: SetFit) -> SetFit:
        while len(current.members) > 1:
            drops = [evaluate(tuple(m for m in current.members if m != out), current) for out in current.members]
            drops = [d for d in drops if d.admissible and d.score >= current.score]
            if not drops:
                break
            current = max(drops, key=lambda d: d.score)
        return current

    def swap(current: SetFit, allowed: set[str]) -> SetFit | None:
        useful = [n for n in allowed if n not in current.members and n in known and known[n].score > 0]
        best = None
        for out in current.members:
            for name in useful:
                members = tuple(m for m in current.members if m != out) + (name,)
                if overlapping(name, members[:-1]):
                    continue
                s = evaluate(members, current)
                if s.admissible and s.score > current.score and (best is None or s.score > best.score):
                    best = s
        return best

    def search(allowed: set[str]) -> SetFit:
        current = empty
        for _ in range(3 * MAX_MEMBERS):
            grown = forward(current, allowed) if len(current.members) < MAX_MEMBERS else None
            if grown is not None:
                current = backward(grown)
                continue
            swapped = swap(current, allowed)
            if swapped is None:
                break
            current = backward(swapped)
        return current

    physical = {n for n in specs if not EFFECTS[n].lumped}
    current = search(physical)
    if physical != set(specs):
        anything = search(set(specs))
        if anything.score - current.score > score_noise(current.fit.heldout_sq, anything.fit.heldout_sq):
            current = anything
    shares = member_shares(problem, current,
                           lambda out: evaluate(tuple(m for m in current.members if m != out), current).fit)
    va = problem.split.val
    base = problem.predict([])
    return Selection(current, list(tried.values()), reference, shares,
                     group_rms((problem.measured - base)[va]), reference.group_rms_after,
                     group_rms((problem.measured - current.fit.prediction)[va]))


def member_shares(problem: Problem, chosen: SetFit, without: Callable[[str], FitResult]) -> list[MemberShare]:
    """For each member of ``chosen``: the residual group it explains most, with the held-out RMS of that
    group when the member is dropped and the others refitted (``without(member)``) and in the joint fit."""
    va = problem.split.val
    fit = chosen.fit
    out = []
    for name in chosen.members:
        other = without(name).prediction
        r_without = group_rms((problem.measured - other)[va])
        gain = group_gain((problem.measured - other)[va], (problem.measured - fit.prediction)[va], problem.sigma)
        group = max(GROUPS, key=gain.get)  # in weighted units: forces and torques compare
        out.append(MemberShare(name, group, r_without[group], fit.group_rms_after[group], fit.prediction - other))
    return out
