"""The simulated Crazyflie firmware's commander and estimator behaviour (what ``sim-server`` runs).

Modelled on the stock firmware (reference/CRAZYFLIE.md):

- thrust lock: legacy setpoints give no thrust until one with thrust 0 has
  arrived; the lock closes again after a stop setpoint, an emergency stop or
  a watchdog shutdown;
- thrust below 1000 counts -> 0, capped at 60000 (see :mod:`.setpoint`);
- watchdog: no setpoint for 0.5 s -> level out (roll and pitch angle 0, yaw
  rate 0, thrust kept); 2 s -> motors off;
- thrust 0 -> motors off and the rate PID reset;
- rate or angle mode per axis from ``flightmode.stabModeRoll/Pitch/Yaw``
  (0 rate, 1 angle); angle mode and the level-out use a P loop on the
  attitude with the ``pid_attitude.*_kp`` gains (deg/s per deg);
- the Kalman position variance ``kalman.varP*`` starts high after
  ``kalman.resetEstimation`` and decays as the estimate converges.

All rates here are body FLU in rad/s; the wire signs live in :mod:`.setpoint`.
"""

from __future__ import annotations

import math
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass

import torch

from ..frames import euler_from_quat
from .setpoint import legacy_thrust_to_fraction, legacy_wire_to_rates, manual_wire_to_rates

WATCHDOG_LEVEL_S = 0.5
WATCHDOG_SHUTDOWN_S = 2.0
AXES = ("Roll", "Pitch", "Yaw")


@dataclass
class _Setpoint:
    values: tuple[float, float, float]  # rad/s, or rad for axes in angle mode
    angle_axes: tuple[bool, bool, bool]
    thrust: float  # command fraction
    t: float  # clock time it arrived, s


class FirmwareCommander:
    """Turns received setpoints into the rate loop's input (thrust fraction, FLU rate targets rad/s).

    ``params(name) -> value`` reads the simulated firmware's parameters; ``clock()`` is in s.
    Thread-safe: the radio thread feeds setpoints, the 500 Hz loop calls :meth:`command`.
    """

    def __init__(self, params: Callable[[str], float], clock: Callable[[], float] = time.monotonic):
        self._param = params
        self._clock = clock
        self._lock = threading.Lock()
        self._sp: _Setpoint | None = None
        self.thrust_locked = True
        self.emergency_stopped = False
        self.watchdog_state = "idle"  # idle | active | level | shutdown

    def _angle_axes(self) -> tuple[bool, bool, bool]:
        return tuple(int(self._param(f"flightmode.stabMode{a}")) == 1 for a in AXES)

    def legacy(self, wire: tuple[float, float, float], thrust_counts: int) -> None:
        """A legacy RPYT setpoint (port 3) as the three wire floats and the u16 thrust."""
        with self._lock:
            fraction = 0.0 if self.thrust_locked or self.emergency_stopped else legacy_thrust_to_fraction(thrust_counts)
            if self.thrust_locked and thrust_counts == 0:
                self.thrust_locked = False
            self._sp = _Setpoint(legacy_wire_to_rates(wire), self._angle_axes(), fraction, self._clock())

    def manual(self, wire: tuple[float, float, float], thrust_counts: int, rate: bool) -> None:
        """A generic type-11 manual setpoint: no thrust lock, yaw rate without the legacy negation."""
        with self._lock:
            fraction = 0.0 if self.emergency_stopped else legacy_thrust_to_fraction(thrust_counts)
            angles = (not rate, not rate, False)
            self._sp = _Setpoint(manual_wire_to_rates(wire), angles, fraction, self._clock())

    def stop(self) -> None:
        """The generic stop setpoint: motors off, thrust lock closed."""
        with self._lock:
            self._sp = None
            self.thrust_locked = True

    def emergency_stop(self) -> None:
        """Supervisor/localization emergency stop (or ``stabilizer.stop``): motors off until restart."""
        with self._lock:
            self._sp = None
            self.thrust_locked = True
            self.emergency_stopped = True

    def command(self, q: torch.Tensor) -> "tuple[float, tuple[float, float, float]] | None":
        """The rate loop's input now, for the vehicle attitude ``q`` (w, x, y, z); None = motors off."""
        with self._lock:
            sp = self._sp
            if sp is None:
                self.watchdog_state = "idle"
                return None
            age = self._clock() - sp.t
            if age > WATCHDOG_SHUTDOWN_S:
                self._sp = None
                self.thrust_locked = True
                self.watchdog_state = "shutdown"
                return None
            if age > WATCHDOG_LEVEL_S:
                self.watchdog_state = "level"
                sp = _Setpoint((0.0, 0.0, 0.0), (True, True, False), sp.thrust, sp.t)
            else:
                self.watchdog_state = "active"
        if sp.thrust <= 0.0:
            return None
        if not any(sp.angle_axes):
            return sp.thrust, sp.values
        angles = euler_from_quat(q.reshape(4).double()).tolist()
        rates = []
        for i, axis in enumerate(AXES):
            if sp.angle_axes[i]:
                error = sp.values[i] - angles[i]
                if i == 2:
                    error = math.remainder(error, 2 * math.pi)
                rates.append(float(self._param(f"pid_attitude.{axis.lower()}_kp")) * error)
            else:
                rates.append(sp.values[i])
        return sp.thrust, tuple(rates)


class KalmanVariance:
    """The position variance (m^2) the simulated Kalman filter reports: high after a reset, then decaying."""

    def __init__(self, initial: float = 1.0, floor: float = 1e-5, tau: float = 0.08,
                 clock: Callable[[], float] = time.monotonic):
        self.initial, self.floor, self.tau = initial, floor, tau
        self._clock = clock
        self._t_reset = clock()

    def reset(self) -> None:
        self._t_reset = self._clock()

    def value(self) -> float:
        return self.floor + self.initial * math.exp(-(self._clock() - self._t_reset) / self.tau)
