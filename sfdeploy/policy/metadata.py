"""Policy metadata: everything a runtime needs to fly a policy besides its weights."""

from dataclasses import dataclass, field

from ..errors import InputError
from ..vehicle.model import VehicleModel, vehicle_from_dict, vehicle_to_dict
from .action import ActionScaling
from .observation import ObservationSpec


@dataclass
class PolicyMetadata:
    """name; observation layout; action scaling to CTBR; network widths; control period (s);
    the vehicle model it was trained for; free-form provenance of its training or import."""

    name: str
    observation: ObservationSpec
    action: ActionScaling
    hidden: list[int]
    control_period: float
    vehicle: VehicleModel
    provenance: dict = field(default_factory=dict)

    def to_dict(self) -> dict:
        return {
            "name": self.name,
            "observation": self.observation.to_dict(),
            "action": self.action.to_dict(),
            "network": {"actor_hidden": list(self.hidden), "activation": "elu", "layer_norm": True,
                        "output": "tanh(mean)"},
            "control_period": self.control_period,
            "vehicle": vehicle_to_dict(self.vehicle),
            "provenance": self.provenance,
        }

    @staticmethod
    def from_dict(d: object) -> "PolicyMetadata":
        if not isinstance(d, dict):
            raise InputError("policy metadata: expected a mapping")
        try:
            return PolicyMetadata(
                name=str(d["name"]),
                observation=ObservationSpec.from_dict(d["observation"]),
                action=ActionScaling.from_dict(d["action"]),
                hidden=[int(h) for h in d["network"]["actor_hidden"]],
                control_period=float(d["control_period"]),
                vehicle=vehicle_from_dict(d["vehicle"]),
                provenance=dict(d.get("provenance", {})),
            )
        except (KeyError, TypeError, ValueError) as e:
            raise InputError(f"policy metadata: missing or malformed field {e}") from None
