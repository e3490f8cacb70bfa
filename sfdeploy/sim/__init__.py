"""The bundled simulator: batched rigid-body quadrotor dynamics, motors, rate controller (effects:
:mod:`sfdeploy.effects`)."""

from .simulator import Simulator

__all__ = ["Simulator"]
