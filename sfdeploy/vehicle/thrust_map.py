"""Thrust maps: per-motor thrust in N as a function of the motor command and battery voltage.

The motor command is the firmware's command fraction ``c`` in [0, 1]
(PWM counts / 65536, see :mod:`sfdeploy.units`). Each map has a forward
direction (command -> steady-state thrust, used by the simulator) and an
inverse (thrust -> command, used by links to turn a CTBR thrust in N into the
vehicle's native command). Both accept torch tensors of any shape.

Kinds
- ``simpleflight``: f = k_f * max_rotor_speed^2 * c (rotor speed = max * sqrt(c)),
  the SimpleFlight simulator's motor model; independent of the battery.
- ``quadratic_pwm``: f = a0 + a1 c + a2 c^2 (coefficients in N), independent of the battery.
- ``cubic_vmotor``: f = b0 + b1 v + b2 v^2 + b3 v^3 with v = vbat * c the mean motor
  voltage in V (Bitcraze's system-id model).
- ``px4_curve``: f = k vbat^e (F c^2 + (1 - F) c) with coefficients (k N/V^e, e, F): PX4's
  thrust-curve model, F = THR_MDL_FAC, c the motor output; with e = 0 the battery does not
  matter and k is the full-command thrust in N (a voltage law as in px4ctrl's K1 V^K2 term).
"""

from dataclasses import dataclass

import torch

from ..errors import InputError
from ..validation import check_keys, is_number, short

KINDS = ("simpleflight", "quadratic_pwm", "cubic_vmotor", "px4_curve")


def px4_thrust_curve(c: torch.Tensor, fac: float) -> torch.Tensor:
    """PX4's thrust model: relative thrust F c^2 + (1 - F) c (0..1) of motor output c (0..1), F = THR_MDL_FAC."""
    return torch.addcmul((1.0 - fac) * c, c, c, value=fac)


def px4_thrust_curve_inverse(rel: torch.Tensor, fac: float) -> torch.Tensor:
    """Motor output c in [0, 1] for relative thrust ``rel`` (what PX4's output stage does with THR_MDL_FAC)."""
    rel = torch.as_tensor(rel).clamp(0.0, 1.0)
    if fac == 0.0:
        return rel
    root = torch.add(torch.full_like(rel, (1.0 - fac) ** 2), rel, alpha=4.0 * fac).sqrt()
    return torch.add(root, -(1.0 - fac)).mul(0.5 / fac).clamp(0.0, 1.0)


@dataclass(frozen=True)
class ThrustMap:
    """A per-motor thrust curve. ``coeffs`` are in N (per power of c or of volts)."""

    kind: str
    coeffs: tuple[float, ...]

    @property
    def depends_on_voltage(self) -> bool:
        """True if the thrust at a fixed command changes with the battery voltage."""
        return self.kind == "cubic_vmotor" or (self.kind == "px4_curve" and self.coeffs[1] != 0.0)

    def scaled(self, factor: float) -> "ThrustMap":
        """The map with every thrust multiplied by ``factor`` (a refitted k_f at the same rotor speeds)."""
        if self.kind == "px4_curve":  # (k, voltage exponent, curve factor): only k is a thrust
            return ThrustMap(self.kind, (self.coeffs[0] * factor, *self.coeffs[1:]))
        return ThrustMap(self.kind, tuple(c * factor for c in self.coeffs))

    def thrust(self, command: torch.Tensor, vbat: torch.Tensor | float) -> torch.Tensor:
        """Steady-state thrust of one motor in N for command fraction(s) in [0, 1] and battery volts."""
        c = torch.as_tensor(command).clamp(0.0, 1.0)
        if self.kind == "simpleflight":
            return self.coeffs[0] * c
        if self.kind == "px4_curve":
            k, e, fac = self.coeffs
            return k * torch.as_tensor(vbat, dtype=c.dtype) ** e * px4_thrust_curve(c, fac)
        x = c if self.kind == "quadratic_pwm" else c * torch.as_tensor(vbat, dtype=c.dtype)
        out = torch.zeros_like(x)
        for k in reversed(self.coeffs):
            out = out * x + k
        return out.clamp_min(0.0)

    def command(self, thrust: torch.Tensor, vbat: torch.Tensor | float) -> torch.Tensor:
        """Command fraction in [0, 1] that gives ``thrust`` N per motor at ``vbat`` V (clamped to the range)."""
        f = torch.as_tensor(thrust)
        if self.kind == "simpleflight":
            return (f / self.coeffs[0]).clamp(0.0, 1.0)
        if self.kind == "px4_curve":
            k, e, fac = self.coeffs
            return px4_thrust_curve_inverse(f / (k * torch.as_tensor(vbat, dtype=f.dtype) ** e), fac)
        # Newton's method on the monotone polynomial in x, started from a linear guess.
        scale = 1.0 if self.kind == "quadratic_pwm" else torch.as_tensor(vbat, dtype=f.dtype)
        f_max = self.thrust(torch.ones_like(f), vbat)
        x = (f / f_max.clamp_min(1e-9)).clamp(0.0, 1.0) * scale
        for _ in range(8):
            val = torch.zeros_like(x)
            der = torch.zeros_like(x)
            for k in reversed(self.coeffs):
                der = der * x + val
                val = val * x + k
            x = x - (val - f) / der.clamp_min(1e-9)
        return (x / scale).clamp(0.0, 1.0)

    def to_dict(self) -> dict:
        """The YAML form."""
        if self.kind == "simpleflight":
            return {"kind": self.kind}
        return {"kind": self.kind, "coeffs": [float(c) for c in self.coeffs]}

    @staticmethod
    def from_dict(d: object, simpleflight_full_thrust: float, field: str = "thrust_map") -> "ThrustMap":
        """Parse and validate the YAML form; errors name ``field``.

        A ``simpleflight`` map carries no coefficients of its own: its full-command
        thrust is ``simpleflight_full_thrust`` = k_f * max_rotor_speed^2 (N).
        """
        if not isinstance(d, dict):
            raise InputError(f"{field}: expected a mapping with 'kind' and 'coeffs'")
        check_keys(d, ("kind", "coeffs"), f"{field}.")
        kind = d.get("kind")
        if kind not in KINDS:
            raise InputError(f"{field}.kind: {short(kind)} is not one of {', '.join(KINDS)}")
        if kind == "simpleflight":
            if "coeffs" in d:
                raise InputError(f"{field}.coeffs: the simpleflight map is set by k_f and max_rotor_speed alone")
            d = {"coeffs": [simpleflight_full_thrust]}
        coeffs = d.get("coeffs")
        n = {"simpleflight": 1, "quadratic_pwm": 3, "cubic_vmotor": 4, "px4_curve": 3}[kind]
        if not isinstance(coeffs, list) or len(coeffs) != n or not all(is_number(c) for c in coeffs):
            raise InputError(f"{field}.coeffs: {kind} needs a list of {n} numbers, got {short(coeffs)}")
        if kind == "px4_curve" and not (0.0 <= coeffs[2] <= 1.0 and 0.0 <= coeffs[1] <= 3.0):
            raise InputError(f"{field}.coeffs: px4_curve needs THR_MDL_FAC in 0..1 and a voltage exponent in 0..3, "
                             f"got {coeffs[2]!r} and {coeffs[1]!r}")
        tm = ThrustMap(kind, tuple(float(c) for c in coeffs))
        full = float(tm.thrust(torch.tensor(1.0, dtype=torch.float64), 4.0))
        if not 1e-4 < full < 1e3:
            raise InputError(f"{field}: full-command thrust {full:.4g} N per motor is outside 1e-4..1e3 N")
        grid = torch.linspace(0.05, 1.0, 50, dtype=torch.float64)
        if (tm.thrust(grid, 4.0).diff() <= 0).any():
            raise InputError(f"{field}: thrust must increase with the command over 0.05..1")
        return tm
