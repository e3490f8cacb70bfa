"""The bundled simulator: batched rigid-body quadrotor dynamics, motors, rate controller, effects."""

from .effects import EFFECTS, Effect, make_effect, parse_effects_spec
from .simulator import Simulator

__all__ = ["EFFECTS", "Effect", "Simulator", "make_effect", "parse_effects_spec"]
