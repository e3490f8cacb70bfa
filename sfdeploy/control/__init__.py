"""Controllers: the learned policy and the classical geometric baseline, behind one interface."""

from .base import Controller
from .geometric import GeometricController
from .policy_controller import PolicyController

__all__ = ["Controller", "GeometricController", "PolicyController"]
