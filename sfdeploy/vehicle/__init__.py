"""Vehicle models: physical parameters, thrust maps and the low-level controller, loaded from YAML."""

from .model import RateControllerConfig, VehicleModel, load_vehicle, save_vehicle
from .thrust_map import ThrustMap

__all__ = ["RateControllerConfig", "ThrustMap", "VehicleModel", "load_vehicle", "save_vehicle"]
