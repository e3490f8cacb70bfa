"""Model check: replay a flight log through the vehicle model, see where it fails, find and add the missing effect.

Modules: :mod:`.replay` (the model along a log), :mod:`.regimes` (where it fails),
:mod:`.candidates` (fitting and ranking the missing effects, k_f as a nuisance),
:mod:`.identifiability` (is a fitted term determined by the log), :mod:`.selection` (the best
set of effects), :mod:`.check` (the whole check), :mod:`.refit` (``model add``), :mod:`.synth`
(``simulate-log``), :mod:`.plots`.
"""

from ..effects import EFFECTS

CANDIDATES = tuple(name for name, cls in EFFECTS.items() if cls.candidate)
"""Effects (of :mod:`sfdeploy.effects`) the model check tries, in this order: those with a fit specification."""
