"""Policies: networks, observation and action conventions, safe import, export and runtime."""

from .action import ActionScaling
from .export import LoadedPolicy, export_bundle, load_policy
from .metadata import PolicyMetadata
from .network import Actor, Critic
from .observation import ObservationSpec, build_observation, observe

__all__ = ["ActionScaling", "Actor", "Critic", "LoadedPolicy", "ObservationSpec", "PolicyMetadata",
           "build_observation", "export_bundle", "load_policy", "observe"]
