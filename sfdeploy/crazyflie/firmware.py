"""The simulated Crazyflie firmware's commander and estimator behaviour (what ``sim-server`` runs).

Modelled on the stock firmware (reference/CRAZYFLIE.md; crazyflie-firmware ``commander.c``,
``crtp_commander_rpyt.c``, ``controller_pid.c``):

- one current setpoint with a priority: a setpoint replaces it if its priority is at
  least the current one (high-level commander 1 < CRTP 2); a CRTP setpoint stops the
  high-level commander; ``send_notify_setpoint_stop`` (relax priority) hands over to it,
  from the current state; at boot the priority is 0, so the idle high-level commander's
  null setpoint (motors off) holds;
- the high-level commander (:mod:`sfdeploy.sim.high_level`) is asked for its setpoint at
  100 Hz and offers it at priority 1;
- thrust lock: legacy setpoints give no thrust until one with thrust 0 has arrived; the
  lock closes again after a stop setpoint, an emergency stop or a watchdog shutdown;
- legacy thrust below 1000 counts -> 0, capped at 60000 (see :mod:`.setpoint`); legacy
  roll, pitch and yaw are rates or angles per ``flightmode.stabModeRoll/Pitch/Yaw`` (0 rate,
  1 angle);
- watchdog: a setpoint older than 0.5 s -> level out (roll and pitch angle 0, yaw rate 0,
  x and y released, z and thrust kept); 2 s -> motors off;
- the controller is the firmware PID cascade (:mod:`sfdeploy.sim.pid_cascade`), except that a
  setpoint of body rates on all three axes with no position control (the CTBR path: legacy
  or manual setpoints in rate mode) goes straight to the rate loop, yaw rate included (the
  firmware would move a yaw-angle setpoint at that rate and close an angle loop on it; the
  SimpleFlight simulator, and so the policies, use the rate directly);
- an emergency stop (supervisor, localization or ``stabilizer.stop``) cuts the motors until restart;
- the Kalman position variance ``kalman.varP*`` starts high after ``kalman.resetEstimation``
  and decays as the estimate converges.

All rates here are body FLU in rad/s; the wire signs live in :mod:`.setpoint`.
"""

from __future__ import annotations

import dataclasses
import enum
import math
import threading
import time
from collections.abc import Callable

from ..frames import euler_from_quat_floats
from ..sim.firmware_setpoint import Mode, Setpoint, Vec3, null_setpoint
from ..sim.high_level import HighLevelCommander
from ..sim.pid_cascade import PidCascade
from .setpoint import legacy_thrust_to_fraction, legacy_wire_to_angles, legacy_wire_to_rates, manual_wire_to_rates

WATCHDOG_LEVEL_S = 0.5
WATCHDOG_SHUTDOWN_S = 2.0
HL_PERIOD_S = 0.01  # RATE_HL_COMMANDER 100 Hz
PRIORITY_DISABLE, PRIORITY_HIGHLEVEL, PRIORITY_CRTP = 0, 1, 2
AXES = ("Roll", "Pitch", "Yaw")


class WatchdogState(enum.Enum):
    """The firmware's setpoint watchdog: what the age of the current setpoint does to it."""

    IDLE = "idle"  # the null setpoint (motors off): nothing to watch
    ACTIVE = "active"  # a setpoint younger than WATCHDOG_LEVEL_S: flown as given
    LEVEL = "level"  # older than WATCHDOG_LEVEL_S: roll and pitch levelled, yaw rate 0, x and y released
    SHUTDOWN = "shutdown"  # older than WATCHDOG_SHUTDOWN_S: motors off, thrust lock closed


def _is_null(sp: Setpoint) -> bool:
    return sp.thrust <= 0.0 and all(m == Mode.DISABLE for m in sp.modes())


class FirmwareCommander:
    """Setpoints in, the rate loop's input (thrust fraction, FLU rate targets rad/s) out, ``dt`` s per tick.

    ``params(name) -> value`` reads the simulated firmware's parameters; ``clock()`` (s) times
    setpoint arrivals for the watchdog; the high-level commander plans in simulation time (the
    ``sim_time`` given to :meth:`command`), so a slow host slows the vehicle and its plans alike;
    ``console(text)`` prints a line on the firmware console. Thread-safe: the radio thread
    feeds setpoints and commands, the rate loop calls :meth:`command`.
    """

    def __init__(self, params: Callable[[str], float], clock: Callable[[], float] = time.monotonic,
                 dt: float = 0.002, console: Callable[[str], None] = lambda text: None):
        self._param = params
        self._clock = clock
        self._lock = threading.Lock()
        self.cascade = PidCascade(params, dt)
        self._sim_t = 0.0
        self.hl = HighLevelCommander(lambda: self._sim_t, console)
        self._hl_every = max(1, round(HL_PERIOD_S / dt))
        self._tick = 0
        self._sp = null_setpoint()
        self._sp_t = clock()
        self._priority = PRIORITY_DISABLE
        self._state: tuple[Vec3, Vec3, float] = ((0.0, 0.0, 0.0), (0.0, 0.0, 0.0), 0.0)  # p, v, yaw last seen
        self.thrust_locked = True
        self.emergency_stopped = False
        self.watchdog_state = WatchdogState.IDLE

    @property
    def setpoint_source(self) -> str:
        """What produced the setpoint being flown (for the status line)."""
        return self._sp.source

    def _set(self, sp: Setpoint, priority: int) -> bool:
        """commanderSetSetpoint (call with the lock held); True if it was taken."""
        if priority < self._priority:
            return False
        self._sp, self._sp_t, self._priority = sp, self._clock(), priority
        if priority > PRIORITY_HIGHLEVEL:
            self.hl.stop()
        return True

    def setpoint(self, sp: Setpoint) -> None:
        """A setpoint from the radio (generic commander types), at CRTP priority."""
        with self._lock:
            self._set(sp, PRIORITY_CRTP)

    def legacy(self, wire: tuple[float, float, float], thrust_counts: int) -> None:
        """A legacy RPYT setpoint (port 3) as the three wire floats and the u16 thrust."""
        with self._lock:
            fraction = 0.0 if self.thrust_locked or self.emergency_stopped else legacy_thrust_to_fraction(thrust_counts)
            if self.thrust_locked and thrust_counts == 0:
                self.thrust_locked = False
            rates, angles = legacy_wire_to_rates(wire), legacy_wire_to_angles(wire)
            angle = [int(self._param(f"flightmode.stabMode{a}")) == 1 for a in AXES]
            modes = [Mode.ABS if a else Mode.VELOCITY for a in angle]
            sp = Setpoint(mode_roll=modes[0], mode_pitch=modes[1], mode_yaw=modes[2],
                          attitude=tuple(v if a else 0.0 for v, a in zip(angles, angle)),
                          attitude_rate=tuple(0.0 if a else v for v, a in zip(rates, angle)),
                          thrust=fraction, source="legacy RPYT")
            self._set(sp, PRIORITY_CRTP)

    def manual(self, wire: tuple[float, float, float], thrust_counts: int, rate: bool) -> None:
        """A generic type-11 manual setpoint: no thrust lock, yaw rate without the legacy negation."""
        values = manual_wire_to_rates(wire)
        mode = Mode.VELOCITY if rate else Mode.ABS
        sp = Setpoint(mode_roll=mode, mode_pitch=mode, mode_yaw=Mode.VELOCITY,
                      attitude=(0.0, 0.0, 0.0) if rate else (values[0], values[1], 0.0),
                      attitude_rate=(values[0], values[1], values[2]) if rate else (0.0, 0.0, values[2]),
                      thrust=0.0 if self.emergency_stopped else legacy_thrust_to_fraction(thrust_counts),
                      source="manual")
        with self._lock:
            self._set(sp, PRIORITY_CRTP)

    def stop(self) -> None:
        """The generic stop setpoint: motors off, thrust lock closed."""
        with self._lock:
            self._set(null_setpoint(), PRIORITY_CRTP)
            self.thrust_locked = True

    def relax_priority(self) -> None:
        """``send_notify_setpoint_stop``: the high-level commander may take over, from the current state."""
        with self._lock:
            self.hl.tell_state(*self._state)
            self._priority = PRIORITY_HIGHLEVEL

    def emergency_stop(self) -> None:
        """Supervisor/localization emergency stop (or ``stabilizer.stop``): motors off until restart."""
        with self._lock:
            self._sp, self._sp_t = null_setpoint(), self._clock()
            self.thrust_locked = True
            self.emergency_stopped = True
            self.hl.blocked = True
            self.hl.stop()

    @property
    def target_position(self) -> Vec3:
        """The position of the setpoint being flown, m (the firmware's ``ctrltarget.x/y/z``)."""
        return self._sp.position

    def command(self, p: Vec3, v: Vec3, q: tuple[float, float, float, float],
                sim_time: float) -> tuple[float, Vec3] | None:
        """The rate loop's input at ``sim_time`` s for the vehicle state (p m, v m/s world, q (w, x, y, z));
        None = motors off."""
        attitude = euler_from_quat_floats(q)
        with self._lock:
            self._sim_t = sim_time
            self._state = (p, v, attitude[2])
            if self._tick % self._hl_every == 0 and not self.emergency_stopped:
                self._set(self.hl.setpoint(p, v, attitude[2]), PRIORITY_HIGHLEVEL)
            self._tick += 1
            sp, age = self._sp, self._clock() - self._sp_t
            if _is_null(sp):
                self.watchdog_state = WatchdogState.IDLE
            elif age > WATCHDOG_SHUTDOWN_S:
                self._sp = sp = null_setpoint()
                self.thrust_locked = True
                self.watchdog_state = WatchdogState.SHUTDOWN
            elif age > WATCHDOG_LEVEL_S:
                self.watchdog_state = WatchdogState.LEVEL
                sp = dataclasses.replace(sp, mode_x=Mode.DISABLE, mode_y=Mode.DISABLE, mode_roll=Mode.ABS,
                                         mode_pitch=Mode.ABS, mode_yaw=Mode.VELOCITY, mode_quat=Mode.DISABLE,
                                         attitude=(0.0, 0.0, 0.0), attitude_rate=(0.0, 0.0, 0.0))
            else:
                self.watchdog_state = WatchdogState.ACTIVE
        if self.emergency_stopped:
            return None
        if sp.is_body_rate():
            self.cascade.release(attitude)
            return None if sp.thrust <= 0.0 else (sp.thrust, sp.attitude_rate)
        return self.cascade.step(sp, p, v, attitude)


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
