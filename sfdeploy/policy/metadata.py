"""Policy metadata: everything a runtime needs to fly a policy besides its weights.

Validated on load, before any network is built or any link opened: the control period within
0.002..0.1 s, 1..8 hidden layers of 1..1024 units, the observation (1..100 future points 1 ms..1 s
apart, ...) and the action scaling within their documented bounds, and the vehicle model.
"""

from dataclasses import dataclass, field

from ..errors import InputError
from ..validation import bounded_int, mapping, number, short, text
from ..vehicle.model import VehicleModel, vehicle_from_dict, vehicle_to_dict
from .action import ActionScaling
from .observation import ObservationSpec

CONTROL_PERIOD_RANGE = (0.002, 0.1)  # s: 500 Hz .. 10 Hz, the control periods a policy may be flown at
HIDDEN_LIMITS = (8, 1024)  # at most 8 hidden layers of at most 1024 units


@dataclass
class PolicyMetadata:
    """name; observation layout; action scaling to CTBR; network widths; control period (s);
    the vehicle model it was trained for (None: unknown, it cannot be retargeted); free-form provenance of
    its training or import."""

    name: str
    observation: ObservationSpec
    action: ActionScaling
    hidden: list[int]
    control_period: float
    vehicle: VehicleModel | None
    provenance: dict = field(default_factory=dict)

    def to_dict(self) -> dict:
        return {
            "name": self.name,
            "observation": self.observation.to_dict(),
            "action": self.action.to_dict(),
            "network": {"actor_hidden": list(self.hidden), "activation": "elu", "layer_norm": True,
                        "output": "tanh(mean)"},
            "control_period": self.control_period,
            "vehicle": None if self.vehicle is None else vehicle_to_dict(self.vehicle),
            "provenance": self.provenance,
        }

    @staticmethod
    def from_dict(d: object) -> "PolicyMetadata":
        """Parse and validate metadata (bounds: :data:`CONTROL_PERIOD_RANGE`, :data:`HIDDEN_LIMITS`, the observation's
        and action's own); fields this version does not read are kept out, not refused (newer documented fields)."""
        d = mapping(d, "policy metadata")
        try:
            return PolicyMetadata(
                name=text(d["name"], "name"),
                observation=ObservationSpec.from_dict(d["observation"]),
                action=ActionScaling.from_dict(d["action"]),
                hidden=_hidden(mapping(d["network"], "network").get("actor_hidden")),
                control_period=number(d, "control_period", *CONTROL_PERIOD_RANGE, "s"),
                vehicle=None if d.get("vehicle") is None else _vehicle(d["vehicle"]),
                provenance=mapping(d.get("provenance", {}), "provenance"),
            )
        except KeyError as e:
            raise InputError(f"policy metadata: missing field {e}") from None
        except InputError as e:
            raise InputError(f"policy metadata: {e}") from None


def _vehicle(v: object) -> VehicleModel:
    try:
        return vehicle_from_dict(v)
    except InputError as e:
        raise InputError(f"vehicle: {e}") from None


def _hidden(v: object) -> list[int]:
    """network.actor_hidden: 1..HIDDEN_LIMITS[0] widths, each an integer in 1..HIDDEN_LIMITS[1]."""
    layers, width = HIDDEN_LIMITS
    if not isinstance(v, list) or not 1 <= len(v) <= layers:
        raise InputError(f"network.actor_hidden: expected a list of 1..{layers} layer widths, got {short(v)}")
    return [bounded_int(h, 1, width, f"network.actor_hidden[{i}]") for i, h in enumerate(v)]
