"""Vehicle model files (``calibration/*.yaml``): load, validate, save.

A vehicle model holds the rigid body (mass, inertia), the rotors (geometry,
spin directions, k_f, k_m, maximum speed, time constant), the thrust map from
motor command to thrust, the battery range, the onboard rate controller that
turns body-rate setpoints into motor commands, the physical effects switched
on for this vehicle, and where each fitted value came from (provenance).

Every field is validated on load; an error names the field and what is wrong.
Units are SI throughout; angles in the file are degrees (``*_deg`` keys).
"""

from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import torch
import yaml

from ..errors import InputError
from ..input_files import load_yaml
from ..units import GRAVITY
from ..validation import check_keys, number, short, text, vector
from .rotors import RotorGeometry
from .thrust_map import ThrustMap

PLATFORM_OF_RATE_CONTROLLER = {"crazyflie_pid": "crazyflie", "px4_rate": "px4"}  # the flight stack a model is for
RATE_CONTROLLER_KINDS = tuple(PLATFORM_OF_RATE_CONTROLLER)
INERTIA_RATIO_RANGE = (0.01, 10.0)
"""Plausible principal moments of inertia as multiples of mass x arm_length^2 (a quadrotor: about 0.1..0.4)."""


@dataclass(frozen=True)
class RateControllerConfig:
    """The vehicle's onboard body-rate controller.

    ``crazyflie_pid``: the Crazyflie firmware ``pid_rate`` controller working in
    deg/s with outputs in PWM units (+-output_limit), followed by the mixer.
    ``px4_rate``: PX4's mc_rate_control, gains acting on rad/s with outputs as
    normalised torque (see :mod:`sfdeploy.sim.rate_control`).
    ``rate_hz`` is how often it runs: 100 (SimpleFlight training) or 500 (firmware).
    """

    kind: str
    rate_hz: float
    kp: tuple[float, float, float]
    ki: tuple[float, float, float]
    kd: tuple[float, float, float]
    i_limit: tuple[float, float, float]
    output_limit: float

    def to_dict(self) -> dict:
        """The YAML form."""
        return {
            "kind": self.kind,
            "rate_hz": self.rate_hz,
            "kp": list(self.kp),
            "ki": list(self.ki),
            "kd": list(self.kd),
            "i_limit": list(self.i_limit),
            "output_limit": self.output_limit,
        }


@dataclass(frozen=True)
class VehicleModel:
    """A quadrotor model in SI units; body frame FLU.

    Rotor i sits at ``arm_length`` from the centre at angle ``rotor_angles_deg[i]``
    from body x, counter-clockwise seen from above. ``rotor_directions[i]`` is the
    spin direction about body +z (+1 counter-clockwise seen from above); the drag
    moment of rotor i on the body is ``-direction * k_m * omega^2`` about z.
    """

    name: str
    mass: float  # kg
    inertia: tuple[tuple[float, float, float], ...]  # kg m^2, 3x3, body frame
    arm_length: float  # m
    rotor_angles_deg: tuple[float, ...]  # deg
    rotor_directions: tuple[int, ...]
    k_f: float  # N / (rad/s)^2
    k_m: float  # N m / (rad/s)^2
    max_rotor_speed: float  # rad/s
    motor_time_constant: float  # s, spin-up (and spin-down unless given)
    motor_time_constant_down: float | None  # s, spin-down if different
    thrust_map: ThrustMap
    battery_nominal: float  # V, used where no measurement exists
    battery_range: tuple[float, float]  # V, plausible readings of a healthy battery
    rate_controller: RateControllerConfig
    effects: dict = field(default_factory=dict)  # effect name -> parameter dict
    description: str = ""
    provenance: dict = field(default_factory=dict)  # field -> {source, date, method}

    # -- derived quantities -------------------------------------------------
    @property
    def platform(self) -> str:
        """The flight stack this model is for ("crazyflie" or "px4"), from its onboard rate controller."""
        return PLATFORM_OF_RATE_CONTROLLER[self.rate_controller.kind]

    @property
    def gravity(self) -> float:
        """m/s^2."""
        return GRAVITY

    @property
    def weight(self) -> float:
        """m g in N."""
        return self.mass * GRAVITY

    @property
    def geometry(self) -> RotorGeometry:
        """Where the rotors sit and how they spin (positions, wrench and mixer matrices)."""
        return RotorGeometry.of(self)

    def inertia_tensor(self, dtype: torch.dtype = torch.float32) -> torch.Tensor:
        """(3, 3) inertia in kg m^2, body frame."""
        return torch.tensor(self.inertia, dtype=dtype)

    def motor_thrust_max(self, vbat: float | None = None) -> float:
        """Thrust of one motor at full command, N."""
        v = self.battery_nominal if vbat is None else vbat
        return float(self.thrust_map.thrust(torch.tensor(1.0, dtype=torch.float64), v))

    def max_collective_thrust(self, vbat: float | None = None) -> float:
        """Collective thrust at full command on all motors, N."""
        return len(self.rotor_directions) * self.motor_thrust_max(vbat)

    def hover_command(self) -> float:
        """Motor command fraction that holds the vehicle in hover at nominal voltage."""
        per_motor = torch.tensor(self.weight / len(self.rotor_directions), dtype=torch.float64)
        return float(self.thrust_map.command(per_motor, self.battery_nominal))

    def with_changes(self, **changes: Any) -> "VehicleModel":
        """A copy with some fields replaced (validated again)."""
        return vehicle_from_dict(vehicle_to_dict(replace(self, **changes)))

    def to_dict(self) -> dict:
        """The YAML form."""
        return vehicle_to_dict(self)


# ---------------------------------------------------------------------------
# Validation helpers: each names the field that is wrong.
# ---------------------------------------------------------------------------


def _inertia(d: dict) -> tuple[tuple[float, float, float], ...]:
    v = d.get("inertia")
    if isinstance(v, list) and len(v) == 3 and all(isinstance(x, (int, float)) for x in v):
        diag = vector(d, "inertia", 3, 1e-8, 10.0, "kg m^2")
        J = [[diag[0], 0.0, 0.0], [0.0, diag[1], 0.0], [0.0, 0.0, diag[2]]]
    elif isinstance(v, list) and len(v) == 3 and all(isinstance(r, list) and len(r) == 3 for r in v):
        J = [list(vector({"row": r}, "row", 3, -10.0, 10.0, "kg m^2", f"inertia[{i}].")) for i, r in enumerate(v)]
        for i in range(3):
            for j in range(3):
                if abs(J[i][j] - J[j][i]) > 1e-12 + 1e-6 * abs(J[i][j]):
                    raise InputError(f"inertia: not symmetric at [{i}][{j}]")
    else:
        raise InputError(f"inertia: expected 3 diagonal values or a 3x3 list in kg m^2, got {short(v)}")
    eig = torch.linalg.eigvalsh(torch.tensor(J, dtype=torch.float64))
    if eig.min() <= 0:
        raise InputError("inertia: not positive definite")
    if (eig.sum() - 2 * eig.max()) < -1e-12:
        raise InputError("inertia: violates the triangle inequality of principal moments (not a physical body)")
    return tuple(tuple(r) for r in J)


def _rate_controller(d: object) -> RateControllerConfig:
    if not isinstance(d, dict):
        raise InputError("rate_controller: expected a mapping")
    check_keys(d, ("kind", "rate_hz", "kp", "ki", "kd", "i_limit", "output_limit"), "rate_controller.")
    kind = d.get("kind")
    if kind not in RATE_CONTROLLER_KINDS:
        raise InputError(f"rate_controller.kind: {short(kind)} is not one of {', '.join(RATE_CONTROLLER_KINDS)}")
    p = "rate_controller."
    return RateControllerConfig(
        kind=kind,
        rate_hz=number(d, "rate_hz", 50.0, 2000.0, "Hz", p),
        kp=vector(d, "kp", 3, 0.0, 1e4, "", p),
        ki=vector(d, "ki", 3, 0.0, 1e4, "", p),
        kd=vector(d, "kd", 3, 0.0, 1e3, "", p),
        i_limit=vector(d, "i_limit", 3, 0.0, 1e4, "", p),
        output_limit=number(d, "output_limit", 1e-3, 1e6, "", p),
    )


_KNOWN_KEYS = {
    "name", "description", "mass", "inertia", "arm_length", "rotor_angles_deg", "rotor_directions",
    "k_f", "k_m", "max_rotor_speed", "motor_time_constant", "motor_time_constant_down", "thrust_map",
    "battery", "rate_controller", "effects", "provenance",
}


def vehicle_from_dict(d: object) -> VehicleModel:
    """Validate a parsed YAML mapping and build the model."""
    if not isinstance(d, dict):
        raise InputError("vehicle file: expected a YAML mapping at the top level")
    check_keys(d, _KNOWN_KEYS)
    name = text(d.get("name"), "name", 100)
    description = d.get("description") or ""
    if not isinstance(description, str) or len(description) > 2000:
        raise InputError(f"description: expected text of at most 2000 characters, got {short(description)}")
    dirs = d.get("rotor_directions")
    if dirs is None:
        raise InputError("rotor_directions: missing (expected 4 values each -1 or 1)")
    if not isinstance(dirs, list) or len(dirs) != 4 or any(x not in (-1, 1) for x in dirs):
        raise InputError(f"rotor_directions: expected 4 values each -1 or 1, got {short(dirs)}")
    if sum(dirs) != 0:
        raise InputError("rotor_directions: two rotors must spin each way")
    k_f = number(d, "k_f", 1e-12, 1e-2, "N/(rad/s)^2")
    max_speed = number(d, "max_rotor_speed", 10.0, 1e5, "rad/s")
    tau_down = d.get("motor_time_constant_down")
    battery = d.get("battery")
    if not isinstance(battery, dict):
        raise InputError("battery: expected a mapping with nominal_voltage and voltage_range")
    check_keys(battery, ("nominal_voltage", "voltage_range"), "battery.")
    vrange = vector(battery, "voltage_range", 2, 0.5, 60.0, "V", "battery.")
    if vrange[0] >= vrange[1]:
        raise InputError("battery.voltage_range: the minimum must be below the maximum")
    nominal = number(battery, "nominal_voltage", vrange[0], vrange[1], "V", "battery.")
    effects = d.get("effects") or {}
    if not isinstance(effects, dict) or not all(isinstance(v, dict) for v in effects.values()):
        raise InputError("effects: expected a mapping of effect name -> parameter mapping")
    provenance = d.get("provenance") or {}
    if not isinstance(provenance, dict):
        raise InputError("provenance: expected a mapping of field -> {source, date, method}")
    model = VehicleModel(
        name=name,
        description=description,
        mass=number(d, "mass", 1e-3, 100.0, "kg"),
        inertia=_inertia(d),
        arm_length=number(d, "arm_length", 1e-3, 5.0, "m"),
        rotor_angles_deg=vector(d, "rotor_angles_deg", 4, -360.0, 360.0, "deg"),
        rotor_directions=tuple(int(x) for x in dirs),
        k_f=k_f,
        k_m=number(d, "k_m", 0.0, 1e-3, "N m/(rad/s)^2"),
        max_rotor_speed=max_speed,
        motor_time_constant=number(d, "motor_time_constant", 1e-4, 2.0, "s"),
        motor_time_constant_down=None
        if tau_down is None
        else number(d, "motor_time_constant_down", 1e-4, 2.0, "s"),
        thrust_map=ThrustMap.from_dict(d.get("thrust_map"), simpleflight_full_thrust=k_f * max_speed**2),
        battery_nominal=nominal,
        battery_range=vrange,
        rate_controller=_rate_controller(d.get("rate_controller")),
        effects={str(k): dict(v) for k, v in effects.items()},
        provenance=dict(provenance),
    )
    lo, hi = INERTIA_RATIO_RANGE
    scale = model.mass * model.arm_length**2
    for axis, moment in zip("xyz", torch.linalg.eigvalsh(torch.tensor(model.inertia, dtype=torch.float64)).tolist()):
        if not lo * scale <= moment <= hi * scale:
            raise InputError(f"inertia: principal moment {moment:.3g} kg m^2 is implausible for {model.mass:g} kg at arm "
                             f"length {model.arm_length:g} m (expected {lo:g}..{hi:g} x mass x arm_length^2 = "
                             f"{lo * scale:.3g}..{hi * scale:.3g} kg m^2)")
    if model.max_collective_thrust() <= model.weight:
        raise InputError(
            f"thrust_map: full thrust {model.max_collective_thrust():.4g} N does not lift the weight "
            f"{model.weight:.4g} N"
        )
    from ..effects import validate_effects

    validate_effects(model.effects, field="effects")
    return model


def vehicle_to_dict(m: VehicleModel) -> dict:
    """The YAML mapping of a model (diagonal inertia written as 3 values)."""
    J = m.inertia
    diagonal = all(J[i][j] == 0.0 for i in range(3) for j in range(3) if i != j)
    d: dict[str, Any] = {
        "name": m.name,
        "description": m.description,
        "mass": m.mass,
        "inertia": [J[0][0], J[1][1], J[2][2]] if diagonal else [list(r) for r in J],
        "arm_length": m.arm_length,
        "rotor_angles_deg": list(m.rotor_angles_deg),
        "rotor_directions": list(m.rotor_directions),
        "k_f": m.k_f,
        "k_m": m.k_m,
        "max_rotor_speed": m.max_rotor_speed,
        "motor_time_constant": m.motor_time_constant,
    }
    if m.motor_time_constant_down is not None:
        d["motor_time_constant_down"] = m.motor_time_constant_down
    d["thrust_map"] = m.thrust_map.to_dict()
    d["battery"] = {"nominal_voltage": m.battery_nominal, "voltage_range": list(m.battery_range)}
    d["rate_controller"] = m.rate_controller.to_dict()
    d["effects"] = {k: dict(v) for k, v in m.effects.items()}
    d["provenance"] = dict(m.provenance)
    return d


def load_vehicle(path: str | Path) -> VehicleModel:
    """Read and validate a vehicle YAML file (bounded: :mod:`sfdeploy.input_files`); raises InputError naming the
    problem."""
    p = Path(path)
    data = load_yaml(p, f"vehicle file {p}")
    try:
        return vehicle_from_dict(data)
    except InputError as e:
        raise InputError(f"vehicle file {p}: {e}") from None


def save_vehicle(model: VehicleModel, path: str | Path, header: str = "") -> Path:
    """Write a model as YAML (with an optional comment header); returns the path."""
    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    text = yaml.safe_dump(vehicle_to_dict(model), sort_keys=False, default_flow_style=None, width=100)
    prefix = "".join(f"# {line}\n" if line else "#\n" for line in header.splitlines())
    p.write_text(prefix + text)
    return p
