"""Model check: replay a flight log through the vehicle model, see where it fails, find and add the missing effect.

Modules: :mod:`.replay` (the model along a log), :mod:`.regimes` (where it fails),
:mod:`.candidates` (fitting and ranking the missing effects, k_f as a nuisance),
:mod:`.identifiability` (is a fitted term determined by the log), :mod:`.selection` (the best
set of effects), :mod:`.check` (the whole check), :mod:`.refit` (``model add``), :mod:`.synth`
(``simulate-log``), :mod:`.plots`.
"""

CANDIDATES = ("rotor_drag", "induced_inflow", "ground_effect", "battery_sag", "motor_asymmetry", "latency",
              "thrust_linear_term", "com_offset", "constant_force", "linear_drag")
"""Effects (of :mod:`sfdeploy.sim.effects`) the model check tries, in this order."""
