"""Physical effects: named, switchable terms with their own parameters.

Every effect is off unless named in a vehicle file (``effects:``), on the
command line (``--effects``) or in code. The same classes serve the simulator,
the model check and training, so a term means the same thing everywhere.

An effect sees :class:`EffectInputs` (state, rotor speeds, per-motor thrust,
battery voltage, time) and may contribute any of:
- ``thrust_scale``: (B, 4) factor on each motor's thrust,
- ``thrust_add``: (B, 4) N added to each motor's thrust,
- ``force_body``: (B, 3) N in the body frame FLU,
- ``force_world``: (B, 3) N in the world frame ENU,
- ``torque_body``: (B, 3) N m in the body frame,
and may hold state that ``advance`` moves forward (wind, battery). Two act on
signals instead of forces: ``latency`` delays the command, ``state_noise``
perturbs what the controller observes.

Spec strings (CLI): ``rotor_drag:k_d=2e-6,ground_effect,motor_asymmetry:scale=1.05/0.95/1/1``
— effects separated by commas, a new effect starts at a bare name or ``name:``,
``key=value`` items after it belong to it, vector values separated by ``/``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import ClassVar

import torch

from ..errors import InputError
from ..validation import short


@dataclass(frozen=True)
class VehicleScale:
    """The sizes of a vehicle that a parameter's plausible range is measured in, so that one range
    fits a 30 g Crazyflie and a 1.5 kg quadrotor alike.

    ``mass`` kg; ``weight`` N; ``arm_length`` m; ``battery_nominal`` V; ``per_rotor_speed`` =
    mass / (sum of the rotor speeds at hover), kg/(rad/s) (a drag coefficient in N/((rad/s)(m/s))
    divided by it is the deceleration per m/s at hover, 1/s); ``hover_thrust_per_rad_s`` = k_f x
    the hover rotor speed, N/(rad/s) (a linear thrust term divided by it is a fraction of the hover
    thrust); ``one`` = 1 (a range in the parameter's own unit).
    """

    mass: float
    weight: float
    arm_length: float
    battery_nominal: float
    per_rotor_speed: float
    hover_thrust_per_rad_s: float
    one: float = 1.0

    @staticmethod
    def of(vehicle) -> "VehicleScale":
        """The scale of a :class:`~sfdeploy.vehicle.VehicleModel` (thrust k_f omega^2 per rotor)."""
        n = len(vehicle.rotor_directions)
        omega = math.sqrt(vehicle.weight / (n * vehicle.k_f))
        return VehicleScale(vehicle.mass, vehicle.weight, vehicle.arm_length, vehicle.battery_nominal,
                            vehicle.mass / (n * omega), vehicle.k_f * omega)


@dataclass(frozen=True)
class Plausible:
    """The physically plausible range of a parameter: ``lo..hi`` times the vehicle size ``per`` (an
    attribute of :class:`VehicleScale`), ``meaning`` says what that ratio is (with its unit). A fitted
    value outside it is a term absorbing something else, not the physics the effect describes."""

    lo: float
    hi: float
    per: str = "one"
    meaning: str = ""

    def problem(self, label: str, value: float, unit: str, scale: VehicleScale) -> str | None:
        """None if ``value`` is plausible, else why not (one phrase; ``unit`` printed after numbers, with
        its leading space)."""
        ratio = value / getattr(scale, self.per)
        if self.lo <= ratio <= self.hi:
            return None
        if self.per == "one":
            return f"{label} = {value:.3g}{unit} is outside the plausible {self.lo:g}..{self.hi:g}{unit}"
        return (f"{label} = {value:.3g}{unit} is {self.meaning} of {ratio:.3g}, outside the plausible "
                f"{self.lo:g}..{self.hi:g}")


@dataclass(frozen=True)
class Param:
    """One effect parameter: default, allowed range (``lo..hi``: values the simulator accepts), unit,
    length (1 = scalar) and the physically plausible range (:class:`Plausible`, per element)."""

    default: float | tuple[float, ...]
    lo: float
    hi: float
    unit: str
    size: int = 1
    doc: str = ""
    plausible: Plausible | None = None


@dataclass
class EffectInputs:
    """What an effect sees, all (B, ...) tensors.

    p, v: world position (m) and velocity (m/s); q: (B, 4) attitude (w, x, y, z) body -> world;
    v_body: velocity in the body frame (m/s); w: body rates (rad/s); rotor_speed: (B, 4) rad/s;
    motor_thrust: (B, 4) k_f omega^2 in N before any effect; vbat: (B,) V; t: (B,) s.
    """

    p: torch.Tensor
    v: torch.Tensor
    q: torch.Tensor
    v_body: torch.Tensor
    w: torch.Tensor
    rotor_speed: torch.Tensor
    motor_thrust: torch.Tensor
    vbat: torch.Tensor
    t: torch.Tensor


class Effect:
    """Base class. Subclasses set ``name``, ``summary``, ``params`` and override hooks."""

    name: ClassVar[str]
    summary: ClassVar[str]
    regime: ClassVar[str] = ""
    params: ClassVar[dict[str, Param]] = {}
    lumped: ClassVar[bool] = False  # a catch-all that overlaps physical effects (the model check prefers those)

    def __init__(self, **values: float | list[float] | tuple[float, ...]):
        self.values: dict[str, float | tuple[float, ...]] = {}
        for key, spec in self.params.items():
            self.values[key] = _check_param(self.name, key, spec, values.pop(key, spec.default))
        if values:
            bad = next(iter(values))
            raise InputError(
                f"{self.name}.{bad}: unknown parameter (known: {', '.join(self.params) or 'none'})"
            )

    @classmethod
    def implausible(cls, values: dict, scale: VehicleScale) -> list[str]:
        """Why parameter ``values`` (a ``{key: value}`` subset) are physically implausible for a vehicle of
        this ``scale``: one phrase per parameter outside its documented plausible range."""
        out = []
        for key, value in values.items():
            spec = cls.params[key]
            if spec.plausible is None:
                continue
            items = [(key, value)] if spec.size == 1 else [(f"{key}[{i}]", v) for i, v in enumerate(value)]
            for label, v in items:
                unit = f" {spec.unit}" if spec.unit else ""
                if (why := spec.plausible.problem(label, float(v), unit, scale)) is not None:
                    out.append(why)
                    break
        return out

    def __getattr__(self, key: str):
        values = self.__dict__.get("values", {})
        if key in values:
            return values[key]
        raise AttributeError(key)

    def tensor(self, key: str, like: torch.Tensor) -> torch.Tensor:
        """A parameter as a tensor on ``like``'s device and dtype."""
        return torch.as_tensor(self.values[key], dtype=like.dtype, device=like.device)

    def to_dict(self) -> dict:
        """Parameter values, vectors as lists (the YAML form)."""
        return {k: (list(v) if isinstance(v, tuple) else v) for k, v in self.values.items()}

    # -- hooks (defaults: no contribution) ----------------------------------
    def reset(self, batch: int, device: torch.device, generator: torch.Generator | None,
              env_ids: torch.Tensor | None = None) -> None:
        """Reset internal state for all envs or ``env_ids``."""

    def advance(self, dt: float, x: EffectInputs, generator: torch.Generator | None) -> None:
        """Move internal state forward by dt seconds."""

    def thrust_scale(self, x: EffectInputs) -> torch.Tensor | None:
        return None

    def thrust_add(self, x: EffectInputs) -> torch.Tensor | None:
        return None

    def force_body(self, x: EffectInputs) -> torch.Tensor | None:
        return None

    def force_world(self, x: EffectInputs) -> torch.Tensor | None:
        return None

    def torque_body(self, x: EffectInputs) -> torch.Tensor | None:
        return None


def _check_param(effect: str, key: str, spec: Param, value) -> float | tuple[float, ...]:
    name = f"{effect}.{key}"
    if spec.size == 1:
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
            raise InputError(f"{name}: expected a number in {spec.unit}, got {short(value)}")
        if not spec.lo <= value <= spec.hi:
            raise InputError(f"{name}: {value} {spec.unit} is outside {spec.lo}..{spec.hi} {spec.unit}")
        return float(value)
    if not isinstance(value, (list, tuple)) or len(value) != spec.size:
        raise InputError(f"{name}: expected {spec.size} numbers in {spec.unit}, got {short(value)}")
    return tuple(_check_param(effect, f"{key}[{i}]", Param(0.0, spec.lo, spec.hi, spec.unit), v)
                 for i, v in enumerate(value))


# ---------------------------------------------------------------------------
# The effects
# ---------------------------------------------------------------------------


def _rotor_speed_drag(x: EffectInputs, coeff: float, axes: tuple[float, float, float]) -> torch.Tensor:
    """-coeff (sum omega) v_body on the selected body axes, N."""
    return -coeff * x.rotor_speed.sum(-1, keepdim=True) * x.v_body * x.v_body.new_tensor(axes)


class RotorDrag(Effect):
    name = "rotor_drag"
    summary = ("blade flapping and induced drag: each spinning rotor pushes back against the "
               "in-plane airspeed, F_xy = -k_d (sum omega) v_body,xy")
    regime = "grows with horizontal speed"
    params = {"k_d": Param(1.8e-6, 0.0, 1e-3, "N/((rad/s)(m/s))", doc="rotor drag coefficient",
                          plausible=Plausible(0.0, 2.0, "per_rotor_speed", "a deceleration per m/s at hover (1/s)"))}

    def force_body(self, x: EffectInputs) -> torch.Tensor:
        return _rotor_speed_drag(x, self.k_d, (1.0, 1.0, 0.0))


class InducedInflow(Effect):
    name = "induced_inflow"
    summary = ("climbing rotors see a higher inflow and lose thrust: "
               "F_z = -k_z (sum omega) v_body,z")
    regime = "grows with climb/descent speed"
    params = {"k_z": Param(7.55e-7, 0.0, 1e-3, "N/((rad/s)(m/s))", doc="inflow coefficient",
                          plausible=Plausible(0.0, 2.0, "per_rotor_speed", "a deceleration per m/s at hover (1/s)"))}

    def force_body(self, x: EffectInputs) -> torch.Tensor:
        return _rotor_speed_drag(x, self.k_z, (0.0, 0.0, 1.0))


class GroundEffect(Effect):
    name = "ground_effect"
    summary = ("near the ground the rotor wake is blocked and thrust rises (Cheeseman-Bennett): "
               "T_IGE/T = 1 / (1 - (R / 4z)^2)")
    regime = "height below a few rotor radii"
    params = {
        "rotor_radius": Param(0.023, 1e-3, 1.0, "m", plausible=Plausible(0.1, 1.0, "arm_length",
                                                                            "a fraction of the arm length")),
        "ground_z": Param(0.0, -100.0, 100.0, "m", doc="height of the ground in the world frame"),
    }

    def thrust_scale(self, x: EffectInputs) -> torch.Tensor:
        # rotor plane height above ground, clamped at R/2 (factor at most 4/3)
        h = (x.p[:, 2:3] - self.ground_z).clamp_min(self.rotor_radius / 2)
        ratio = self.rotor_radius / (4 * h)
        return (1.0 / (1.0 - ratio * ratio)).expand_as(x.motor_thrust)


class BatterySag(Effect):
    name = "battery_sag"
    summary = ("the battery voltage falls with time and load, and motor thrust falls with it "
               "(thrust ~ (vbat/v_nominal)^exponent at a fixed command)")
    regime = "late in the flight and at high thrust"
    params = {
        "v_full": Param(4.15, 1.0, 60.0, "V", doc="open-circuit voltage at t = 0"),
        "drain": Param(0.002, 0.0, 1.0, "V/s", doc="voltage lost per second of flight"),
        "load_drop": Param(0.3, 0.0, 10.0, "V", doc="voltage drop at full collective thrust"),
        "v_nominal": Param(4.0, 1.0, 60.0, "V", doc="voltage at which the thrust map holds",
                           plausible=Plausible(0.8, 1.2, "battery_nominal", "a fraction of the nominal voltage")),
        # a DC motor's thrust at a fixed duty cycle grows with about v^1..v^2 (reference/SYSID.md)
        "exponent": Param(2.0, 0.0, 4.0, "", doc="thrust ~ v^exponent", plausible=Plausible(0.3, 3.0)),
    }

    def voltage(self, x: EffectInputs, max_thrust_per_motor: float) -> torch.Tensor:
        """Loaded battery voltage in V."""
        load = x.motor_thrust.sum(-1) / (4 * max_thrust_per_motor)
        return self.v_full - self.drain * x.t - self.load_drop * load

    scales_thrust = True  # False when the vehicle's thrust map already takes the voltage

    def thrust_scale(self, x: EffectInputs) -> torch.Tensor | None:
        if not self.scales_thrust:
            return None
        return ((x.vbat / self.v_nominal) ** self.exponent).unsqueeze(-1).expand_as(x.motor_thrust)


class MotorAsymmetry(Effect):
    name = "motor_asymmetry"
    summary = "motors and propellers differ: each motor's thrust is scaled by its own factor"
    regime = "shows as a constant torque, largest at high thrust"
    params = {"scale": Param((1.0, 1.0, 1.0, 1.0), 0.5, 1.5, "", size=4, doc="per-motor thrust factor",
                             plausible=Plausible(0.8, 1.2))}

    def thrust_scale(self, x: EffectInputs) -> torch.Tensor:
        return self.tensor("scale", x.motor_thrust).expand_as(x.motor_thrust)


class ThrustLinearTerm(Effect):
    name = "thrust_linear_term"
    summary = "the thrust curve is not purely quadratic in rotor speed: f = k_f omega^2 + k_lin omega"
    regime = "most visible at low rotor speeds"
    params = {"k_lin": Param(0.0, -1e-2, 1e-2, "N/(rad/s)", plausible=Plausible(
        -0.3, 0.3, "hover_thrust_per_rad_s", "a change of the hover thrust by the fraction"))}

    def thrust_add(self, x: EffectInputs) -> torch.Tensor:
        return self.k_lin * x.rotor_speed


class ComOffset(Effect):
    name = "com_offset"
    summary = "the centre of mass is not at the rotor centre: thrust makes a torque -r_com x F"
    regime = "constant torque that grows with thrust"
    params = {"offset": Param((0.0, 0.0, 0.0), -0.5, 0.5, "m", size=3, doc="CoM position in FLU",
                              plausible=Plausible(-0.3, 0.3, "arm_length", "a fraction of the arm length"))}

    def torque_body(self, x: EffectInputs) -> torch.Tensor:
        r = self.tensor("offset", x.p).expand_as(x.p)
        thrust = torch.zeros_like(x.p)
        thrust[:, 2] = x.motor_thrust.sum(-1)
        return -torch.cross(r, thrust, dim=-1)


class ConstantForce(Effect):
    name = "constant_force"
    summary = "a constant external force (a tether, a draught, a mis-estimated mass)"
    regime = "everywhere, independent of the state"
    params = {"force": Param((0.0, 0.0, 0.0), -100.0, 100.0, "N", size=3, doc="force in the world frame",
                             plausible=Plausible(-0.3, 0.3, "weight", "a fraction of the weight"))}

    def force_world(self, x: EffectInputs) -> torch.Tensor:
        return self.tensor("force", x.p).expand_as(x.p)


class LinearDrag(Effect):
    name = "linear_drag"
    summary = "airframe drag proportional to velocity: F = -c v (world frame)"
    regime = "grows with speed"
    # on a rotorcraft most velocity-proportional force is rotor drag and induced inflow (reference/SYSID.md);
    # this term lumps them, one coefficient per direction
    lumped = True
    params = {
        "c_xy": Param(0.01, 0.0, 100.0, "N/(m/s)", plausible=Plausible(0.0, 2.0, "mass", "a deceleration per m/s (1/s)")),
        "c_z": Param(0.0, 0.0, 100.0, "N/(m/s)", plausible=Plausible(0.0, 2.0, "mass", "a deceleration per m/s (1/s)")),
    }

    def force_world(self, x: EffectInputs) -> torch.Tensor:
        return -x.v * x.v.new_tensor([self.c_xy, self.c_xy, self.c_z])


class Wind(Effect):
    name = "wind"
    summary = ("a steady wind with gusts (Ornstein-Uhlenbeck per axis) pushing on the airframe: "
               "F = c_wind * v_wind")
    regime = "random, independent of the vehicle's own motion"
    params = {
        "mean": Param((0.0, 0.0, 0.0), -30.0, 30.0, "m/s", size=3),
        "gust_std": Param(0.5, 0.0, 30.0, "m/s"),
        "gust_time": Param(1.0, 1e-3, 100.0, "s", doc="gust correlation time"),
        "c_wind": Param(0.01, 0.0, 100.0, "N/(m/s)", doc="force per m/s of wind"),
    }

    def reset(self, batch, device, generator, env_ids=None) -> None:
        n = batch if env_ids is None else len(env_ids)
        mean = torch.as_tensor(self.mean, device=device)
        fresh = mean + torch.randn(n, 3, generator=generator, device=device) * self.gust_std
        if env_ids is None:
            self.wind = fresh
        else:
            self.wind[env_ids] = fresh.to(self.wind.dtype)

    def advance(self, dt, x, generator) -> None:
        if self.wind.dtype != x.v.dtype:
            self.wind = self.wind.to(x.v.dtype)
        a = math.exp(-dt / self.gust_time)
        noise = torch.randn(self.wind.shape, generator=generator, device=self.wind.device, dtype=self.wind.dtype)
        mean = self.tensor("mean", self.wind)
        self.wind = mean + a * (self.wind - mean) + self.gust_std * math.sqrt(1 - a * a) * noise

    def force_world(self, x: EffectInputs) -> torch.Tensor:
        return self.c_wind * self.wind


class Latency(Effect):
    name = "latency"
    summary = "the command reaches the motors late (radio, firmware queues): a pure delay"
    regime = "shows in fast manoeuvres"
    params = {"delay": Param(0.01, 0.0, 0.5, "s", doc="rounded to whole control periods",
                             plausible=Plausible(0.0, 0.15))}


class StateNoise(Effect):
    name = "state_noise"
    summary = "the state estimate the controller sees is noisy (Gaussian, per component)"
    regime = "everywhere"
    params = {
        "pos_std": Param(0.002, 0.0, 1.0, "m"),
        "vel_std": Param(0.01, 0.0, 10.0, "m/s"),
        "att_std": Param(0.005, 0.0, 1.0, "rad"),
        "rate_std": Param(0.02, 0.0, 10.0, "rad/s"),
    }


EFFECTS: dict[str, type[Effect]] = {
    cls.name: cls
    for cls in (RotorDrag, InducedInflow, GroundEffect, BatterySag, MotorAsymmetry, ThrustLinearTerm,
                ComOffset, ConstantForce, LinearDrag, Wind, Latency, StateNoise)
}


def make_effect(name: str, params: dict | None = None) -> Effect:
    """Instantiate a named effect with (validated) parameters."""
    if name not in EFFECTS:
        raise InputError(f"effect {short(name)}: unknown (known: {', '.join(EFFECTS)})")
    return EFFECTS[name](**(params or {}))


def validate_effects(effects: dict, field: str = "effects") -> list[Effect]:
    """Build every effect of a ``{name: params}`` mapping; errors are prefixed with ``field``."""
    try:
        return [make_effect(name, params) for name, params in effects.items()]
    except InputError as e:
        raise InputError(f"{field}.{e}") from None


def parse_effects_spec(spec: str) -> dict[str, dict]:
    """Parse a CLI spec such as ``rotor_drag:k_d=2e-6,ground_effect`` into ``{name: params}``."""
    out: dict[str, dict] = {}
    current: str | None = None
    for token in (t.strip() for t in spec.split(",")):
        if not token:
            continue
        if ":" in token or "=" not in token:
            current, _, token = token.partition(":")
            if current in out:
                raise InputError(f"--effects: {current} given twice")
            out[current] = {}
            if not token:
                continue
        if current is None:
            raise InputError(f"--effects: {token!r} must follow an effect name")
        key, _, value = token.partition("=")
        try:
            nums = [float(v) for v in value.split("/")]
        except ValueError:
            raise InputError(f"--effects: {current}.{key}={value!r} is not a number") from None
        out[current][key] = nums[0] if len(nums) == 1 else nums
    validate_effects(out, field="--effects")
    return out


def apply_effects(effects: list[Effect], x: EffectInputs, thrust: torch.Tensor, torque: torch.Tensor
                  ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
    """Every force effect's contribution, in list order: thrust scaled and added per motor, body and
    world forces summed, torques added.

    thrust: (B, 4) N per motor before the effects; torque: (B, 3) N m body. Returns
    ``(force_body (B, 3) N, force_world (B, 3) N, thrust (B, 4) N, torque (B, 3) N m)``. The
    simulator and the model check both call this, so a term means the same thing in both.
    """
    force_body = torch.zeros_like(x.v)
    force_world = torch.zeros_like(x.v)
    for e in effects:
        if (k := e.thrust_scale(x)) is not None:
            thrust = thrust * k
        if (a := e.thrust_add(x)) is not None:
            thrust = thrust + a
        if (f := e.force_body(x)) is not None:
            force_body = force_body + f
        if (f := e.force_world(x)) is not None:
            force_world = force_world + f
        if (m := e.torque_body(x)) is not None:
            torque = torque + m
    return force_body, force_world, thrust, torque
