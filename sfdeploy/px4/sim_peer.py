"""A simulated PX4 that speaks MAVLink over UDP: what ``sfdeploy px4-sim`` runs and the tests fly against.

Like PX4 SITL's offboard link it sends to the companion computer's port (``udpout:127.0.0.1:14540``)
as system 1, component 1, and answers whoever talks back. What it models (reference/PX4.md):
- HEARTBEAT at 1 Hz with the PX4 custom mode (main << 16 | sub << 24) and the armed bit (128);
  it boots disarmed in Hold (AUTO.LOITER) on the ground;
- SET_MESSAGE_INTERVAL for ODOMETRY, LOCAL_POSITION_NED, ATTITUDE_QUATERNION, HIGHRES_IMU,
  SYS_STATUS and EXTENDED_SYS_STATE (the last two at 1 Hz by default; the landed state ON_GROUND or
  IN_AIR from its land detector), sent after each simulator step that is due;
  ODOMETRY is frame LOCAL_NED with its velocity in LOCAL_NED (PX4 >= 1.14) or body FRD (older);
- SET_ATTITUDE_TARGET in body-rate mode (type_mask 128): normalised thrust and FRD rates go to the
  simulator running PX4's rate controller, allocator and thrust curve (``px4_rate``);
- COMMAND_ACK with PX4's rules: OFFBOARD is refused (TEMPORARILY_REJECTED) until setpoints have
  streamed at > 2 Hz for ``offboard_stream_required`` s; arming needs the vehicle landed and, in
  OFFBOARD, a live setpoint stream; disarming needs it landed unless forced (param2 21196);
  commands carrying PX4's own ids (1/1) are ignored;
- offboard loss: with no setpoint for COM_OF_LOSS_T s in OFFBOARD it falls back to Land or Hold
  (COM_OBL_RC_ACT) and says so in a STATUSTEXT; until then it keeps flying the last setpoint;
- Land (descend at MPC_LAND_SPEED) and Hold run PX4's own position control, here the geometric
  baseline with PX4's minimum thrust MPC_THR_MIN 0.12; a land detector (on the ground, slower than
  0.3 m/s, thrust at its minimum or below 70 % of hover, for 0.3 s) and the auto-disarms COM_DISARM_LAND (2 s after landing) and COM_DISARM_PRFLT (10 s armed without take-off).
On a real vehicle t = 0 keeps the motors at idle; here it gives zero thrust.

Faults and lifetime are the simulated Crazyflie's (:mod:`sfdeploy.sim.peer`): ``faults``
(:class:`~sfdeploy.sim.peer.FaultConfig`) loses stream messages at random (the telemetry streams out,
SET_ATTITUDE_TARGET in), cuts everything both ways during an outage, delays every message one way, kills
the peer, or reports another battery voltage in SYS_STATUS; times count from take-off (the first setpoint
with thrust while armed). HEARTBEAT, commands and their acknowledgements, parameters and STATUSTEXT are
lost in an outage only (the link confirms modes and arming by the 1 Hz heartbeat). ``with peer:`` serves
while the block runs; :meth:`serve` (what ``px4-sim`` runs) until a duration, its death, a dead thread or
Ctrl-C.

Input it cannot use never stops it: undecodable datagrams, commands with a non-finite parameter it
needs (DENIED), non-finite setpoints, and with a signing key (``key``) every unsigned or badly
signed message are dropped and counted (``worker.rejected``, reported once per kind as an event).
:attr:`Px4SimPeer.failure` says if its MAVLink or simulator thread died (``px4-sim`` then exits 1).
"""

from __future__ import annotations

import math
import threading
import time
from collections import Counter
from dataclasses import dataclass, field

import torch

from ..control import GeometricController
from ..errors import InputError
from ..frames import flu_to_frd, frd_to_flu, state_enu_flu_to_ned_frd
from ..sim import Simulator
from ..sim.peer import FaultConfig, LinkFaults, SimulatedPeer
from ..sim.realtime import RealtimeVehicle, Snapshot
from ..sim.stepping import Stepper
from ..trajectories import Trajectory
from ..units import microseconds_to_seconds, seconds_to_microseconds, seconds_to_milliseconds, volts_to_millivolts
from ..vehicle import VehicleModel
from ..vehicle.thrust_map import px4_thrust_curve, px4_thrust_curve_inverse
from .mavlink_io import (AUTOPILOT_COMPID, AUTOPILOT_SYSID, BODY_RATE_TYPE_MASK, FORCE_ARM_DISARM, MAIN_AUTO,
                         MAIN_OFFBOARD, MODE_HOLD, MODE_LAND, MODE_OFFBOARD, SUB_LAND, SUB_LOITER, MavlinkWorker,
                         finite, mavlink, mavutil, open_connection, px4_mode_name, result_name, setup_signing)
from .thrust import px4_thrust_for

OFFBOARD_LOSS_ACTIONS = {"land": (MODE_LAND, 4), "hold": (MODE_HOLD, 5)}  # mode, COM_OBL_RC_ACT value
VELOCITY_FRAMES = {"ned": mavlink.MAV_FRAME_LOCAL_NED, "body": mavlink.MAV_FRAME_BODY_FRD}
STREAMS = {mavlink.MAVLINK_MSG_ID_ODOMETRY, mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED,
           mavlink.MAVLINK_MSG_ID_ATTITUDE_QUATERNION, mavlink.MAVLINK_MSG_ID_HIGHRES_IMU,
           mavlink.MAVLINK_MSG_ID_SYS_STATUS, mavlink.MAVLINK_MSG_ID_EXTENDED_SYS_STATE}
DEFAULT_STREAMS = (mavlink.MAVLINK_MSG_ID_SYS_STATUS, mavlink.MAVLINK_MSG_ID_EXTENDED_SYS_STATE)  # at 1 Hz
STREAMS_IN = {mavlink.MAVLINK_MSG_ID_SET_ATTITUDE_TARGET}  # with STREAMS out: what random loss drops
_LAGGING_OVERRUNS = 25  # late simulator steps between two lagging() calls that count as lagging
_RATES_IGNORED = 0b111  # ATTITUDE_TARGET_TYPEMASK_BODY_{ROLL,PITCH,YAW}_RATE_IGNORE
_THRUST_IGNORED = mavlink.ATTITUDE_TARGET_TYPEMASK_THROTTLE_IGNORE
_MIN_STREAM_HZ = 2.0  # PX4 drops out of offboard below 2 Hz of setpoints
_DISARM_PREFLIGHT = 10.0  # COM_DISARM_PRFLT, s
_THR_MIN = 0.12  # MPC_THR_MIN: PX4's position control keeps this much thrust in the air (attitude authority)


@dataclass
class Px4SimConfig:
    """PX4 parameters and behaviour of the simulated vehicle (seconds, m/s)."""

    offboard_loss_timeout: float = 1.0  # COM_OF_LOSS_T
    offboard_loss_action: str = "land"  # COM_OBL_RC_ACT: land (4) or hold (5)
    offboard_stream_required: float = 1.0  # setpoints needed before OFFBOARD is accepted
    disarm_after_land: float = 2.0  # COM_DISARM_LAND
    land_speed: float = 0.7  # MPC_LAND_SPEED
    velocity_frame: str = "ned"  # ODOMETRY velocity frame: ned (LOCAL_NED) or body (BODY_FRD)
    odometry: bool = True  # False: ODOMETRY is not available (as on firmware without the stream)

    def __post_init__(self) -> None:
        if self.offboard_loss_action not in OFFBOARD_LOSS_ACTIONS:
            raise InputError(f"offboard loss action {self.offboard_loss_action!r}: expected land or hold")
        if self.velocity_frame not in VELOCITY_FRAMES:
            raise InputError(f"velocity frame {self.velocity_frame!r}: expected ned or body")
        if not 0.05 <= self.offboard_loss_timeout <= 60.0:
            raise InputError(f"offboard loss timeout {self.offboard_loss_timeout} s: expected 0.05..60 s")


class _HoldOrLand(Trajectory):
    """PX4's Hold (stay at ``point``) or Land (descend from it at ``speed`` m/s into the ground) as a reference."""

    def __init__(self, point: torch.Tensor, t0: float, speed: float = 0.0):
        self.point = point.detach().double().reshape(3)
        self.t0, self.speed = t0, speed
        self.batch_size, self.duration, self.name = 1, math.inf, "land" if speed else "hold"

    def position(self, t: torch.Tensor) -> torch.Tensor:
        t = torch.as_tensor(t, dtype=torch.float64)
        z = self.point[2] - self.speed * (t - self.t0).clamp_min(0.0)
        p = torch.stack((self.point[0].expand_as(t), self.point[1].expand_as(t), z.clamp_min(-1.0)), dim=-1)
        return p.float()


@dataclass
class _Commander:
    """PX4's commander state (guarded by the peer's lock); times are time.monotonic() s."""

    mode: int = MODE_HOLD
    armed: bool = False
    landed: bool = True
    armed_at: float = 0.0
    took_off: bool = False
    low_since: float | None = None
    thrust: float = 0.0  # normalised collective thrust being flown
    setpoint: tuple[float, tuple[float, float, float]] = (0.0, (0.0, 0.0, 0.0))  # t, rates FLU rad/s
    last_setpoint: float = -math.inf
    stream_start: float = -math.inf
    setpoints: int = 0
    target: _HoldOrLand | None = None
    streams: dict[int, float] = field(default_factory=lambda: dict.fromkeys(DEFAULT_STREAMS, 1.0))


class Px4SimPeer(SimulatedPeer):
    """The simulated PX4 (lifetime of :class:`~sfdeploy.sim.peer.SimulatedPeer`); ``events`` records what
    happened as (s since start, text); ``stats`` counts messages: rx (in), tx (out), dropped_in, dropped_out."""

    def __init__(self, vehicle: VehicleModel, uri: str = "udpout:127.0.0.1:14540", config: Px4SimConfig | None = None,
                 effects: dict | None = None, seed: int = 0, rate_hz: float | None = None, compile: bool = False,
                 key: bytes | None = None, faults: FaultConfig | None = None):
        super().__init__()
        self.vehicle = vehicle
        self.config = config or Px4SimConfig()
        self.uri = uri
        self.thrust = px4_thrust_for(vehicle)
        self.sim = Simulator(vehicle, 1, effects=effects, seed=seed, rate_hz=rate_hz, compile=compile)
        if compile:  # compile now, before the wall clock runs
            Stepper(self.sim).step_motors_off()
        self.sim.reset(p=torch.zeros(1, 3), hover=False)
        self._position_control = GeometricController(vehicle)
        self._lock = threading.Lock()
        self._boot = time.monotonic()
        self._c = _Commander(low_since=self._boot - 1.0)  # boots landed
        self._next_heartbeat = 0.0
        self._last_sent: dict[int, float] = {}
        self._peers: set[tuple[int, int]] = set()
        self.events: list[tuple[float, str]] = []
        self.stats: Counter = Counter()
        self.faults = faults or FaultConfig()
        self._faults = LinkFaults(self.faults, seed, self.stats, self._event, self.kill)
        self._overruns_seen = 0
        self.conn = open_connection(uri, AUTOPILOT_SYSID, AUTOPILOT_COMPID)
        self._send_now = self.conn.mav.send
        self.conn.mav.send = self._send  # every message out passes the injected faults
        if key is not None:
            setup_signing(self.conn, key)
        self.signed = key is not None
        self._rejected_seen: set[str] = set()
        self.worker = MavlinkWorker(self.conn, self._receive, self._on_tick, name="px4-sim-mavlink")
        self.realtime = RealtimeVehicle(self.sim, self._command, on_step=self._on_step)

    # -- lifecycle -----------------------------------------------------------
    def _start_threads(self) -> None:
        faults = "" if self.faults.describe() == "none" else f"; faults: {self.faults.describe()}"
        self._event(f"px4-sim up: {self.vehicle.name}, sending to {self.uri}{faults}")
        self._faults.start()
        self.realtime.start()
        with self._lock:  # the land detector sees the state it starts from before any EXTENDED_SYS_STATE goes out
            self._commander(time.monotonic(), self.realtime.snapshot())
        self.worker.start()

    def _stop_threads(self) -> None:
        self._faults.stop()
        self.realtime.stop()
        self.worker.stop()
        self._event(f"px4-sim stopped; input dropped: {self.worker.rejected_text() or 'none'}")

    def _worker_failure(self) -> str | None:
        return self.worker.death() or self.realtime.death()

    def _poll(self) -> None:
        self.report_rejections()

    def lagging(self) -> bool:
        """Whether the simulator fell behind real time (more than 25 late steps) since the previous call."""
        overruns, seen = self.realtime.overruns, self._overruns_seen
        self._overruns_seen = overruns
        return overruns - seen > _LAGGING_OVERRUNS

    def report_rejections(self) -> None:
        """An event the first time each kind of input is rejected (the counts are in :meth:`status`)."""
        for kind in sorted(set(self.worker.rejected) - self._rejected_seen):
            self._rejected_seen.add(kind)
            self._event(f"dropped {kind}: {self.worker.reasons[kind]} (counted from now on)")

    def params(self) -> dict[str, float]:
        """The PX4 parameters it answers PARAM_REQUEST_READ with."""
        c = self.config
        return {"COM_OF_LOSS_T": c.offboard_loss_timeout, "COM_OBL_RC_ACT": OFFBOARD_LOSS_ACTIONS[c.offboard_loss_action][1],
                "COM_DISARM_LAND": c.disarm_after_land, "MPC_LAND_SPEED": c.land_speed,
                "THR_MDL_FAC": self.thrust.thr_mdl_fac, "MPC_THR_HOVER": self.thrust.hover_thrust()}

    def status(self) -> dict:
        """Mode, armed, landed, position (ENU m), setpoints received, simulator overruns."""
        snap = self.realtime.snapshot()
        with self._lock:
            c = self._c
            return {"mode": px4_mode_name(c.mode), "armed": c.armed, "landed": c.landed, "t": snap.t,
                    "position": snap.state.p[0].tolist(), "setpoints": c.setpoints, "overruns": self.realtime.overruns,
                    "rejected": dict(self.worker.rejected)}

    def _event(self, text: str, severity: int | None = None) -> None:
        self.events.append((round(time.monotonic() - self._boot, 3), text))
        if severity is not None:
            self.worker.call(lambda conn: conn.mav.statustext_send(severity, text.encode()[:50]))

    # -- simulator thread: the commander and the command to the rate controller --------------
    def _command(self, sim_t: float) -> tuple[float, tuple[float, float, float]] | None:
        now = time.monotonic()
        snap = self.realtime.snapshot()
        with self._lock:
            c = self._c
            self._commander(now, snap)
            if not c.armed:
                c.thrust = 0.0
                return None
            if c.mode == MODE_OFFBOARD:
                c.thrust, rates = c.setpoint
                return float(px4_thrust_curve_inverse(torch.tensor(c.thrust), self.thrust.thr_mdl_fac)), rates
            if c.landed or c.target is None:
                c.thrust = 0.0
                return 0.0, (0.0, 0.0, 0.0)
            cmd = self._position_control.act(snap.state, c.target, torch.tensor([now - self._boot], dtype=torch.float64))
            u, _ = self.realtime.stepper.firmware_command(cmd)
            c.thrust = max(float(px4_thrust_curve(u, self.thrust.thr_mdl_fac)), _THR_MIN)
            u = px4_thrust_curve_inverse(torch.tensor(c.thrust), self.thrust.thr_mdl_fac)
            return float(u), tuple(cmd.rates[0].tolist())

    def _commander(self, now: float, snap: Snapshot) -> None:
        c, cfg = self._c, self.config
        s = snap.state
        z, speed = float(s.p[0, 2]), float(s.v[0].norm())
        if c.armed and z > 0.1:
            c.took_off = True
        low = z <= 0.02 and speed < 0.3 and c.thrust <= max(0.7 * self.thrust.hover_thrust(), _THR_MIN + 0.01)
        c.low_since = (c.low_since if c.low_since is not None else now) if low else None
        landed = c.low_since is not None and now - c.low_since >= 0.3
        if landed != c.landed:
            c.landed = landed
            self._event("Landing detected" if landed else "Takeoff detected", mavlink.MAV_SEVERITY_INFO)
        if c.armed and c.mode == MODE_OFFBOARD and now - c.last_setpoint > cfg.offboard_loss_timeout:
            mode, _ = OFFBOARD_LOSS_ACTIONS[cfg.offboard_loss_action]
            self._set_mode(mode, s.p[0], now)
            self._event(f"Failsafe: no offboard for {cfg.offboard_loss_timeout:g} s, {px4_mode_name(mode)}",
                        mavlink.MAV_SEVERITY_CRITICAL)
        if c.armed and c.landed:
            if c.took_off and now - c.low_since >= cfg.disarm_after_land + 0.3:
                self._disarm("Disarmed by auto disarm on land")
            elif not c.took_off and now - c.armed_at >= _DISARM_PREFLIGHT:
                self._disarm("Disarmed by auto preflight disarming")

    def _set_mode(self, mode: int, position: torch.Tensor, now: float) -> None:
        c = self._c
        c.mode = mode
        c.target = None if mode == MODE_OFFBOARD else _HoldOrLand(
            position, now - self._boot, self.config.land_speed if mode == MODE_LAND else 0.0)
        self._event(f"mode {px4_mode_name(mode)}")

    def _disarm(self, why: str) -> None:
        self._c.armed = False
        self._event(why, mavlink.MAV_SEVERITY_INFO)

    def _on_step(self, snap: Snapshot) -> None:
        self.worker.call(lambda conn: self._send_streams(conn, snap))

    # -- I/O thread ----------------------------------------------------------
    def _send(self, msg, force_mavlink1: bool = False) -> None:
        """``conn.mav.send`` through the faults: lost, or sent now, or after the delay (on the I/O thread)."""
        if self._faults.dropped(msg.get_msgId() in STREAMS, inbound=False):
            return

        def send() -> None:
            self._send_now(msg, force_mavlink1)
            self.stats["tx"] += 1

        self._faults.later(send, via=self._on_io_thread)

    def _receive(self, msg) -> None:
        """A message in through the faults: lost, or handled now, or after the delay (on the I/O thread)."""
        self.stats["rx"] += 1
        if self._faults.dropped(msg.get_msgId() in STREAMS_IN, inbound=True):
            return
        self._faults.later(lambda: self._on_message(msg), via=self._on_io_thread)

    def _on_io_thread(self, fn) -> None:
        self.worker.call(lambda conn: fn())

    def _on_tick(self, now: float) -> float:
        if now >= self._next_heartbeat:
            self._next_heartbeat = now + 1.0
            with self._lock:
                mode, armed = self._c.mode, self._c.armed
            name = px4_mode_name(mode)
            base = mavutil.px4_map.get(name, (mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED,))[0]
            base |= mavlink.MAV_MODE_FLAG_SAFETY_ARMED if armed else 0
            self.conn.mav.heartbeat_send(mavlink.MAV_TYPE_QUADROTOR, mavlink.MAV_AUTOPILOT_PX4, base, mode,
                                         mavlink.MAV_STATE_ACTIVE if armed else mavlink.MAV_STATE_STANDBY)
        return min(self._next_heartbeat, now + 0.1)

    def _send_streams(self, conn, snap: Snapshot) -> None:
        now = time.monotonic()
        with self._lock:
            due = sorted(m for m, interval in self._c.streams.items()
                         if now - self._last_sent.get(m, -math.inf) >= interval - 0.003)
        if not due:
            return
        body = self.config.velocity_frame == "body"
        s = snap.state
        p, q, v, w = (x.tolist() for x in state_enu_flu_to_ned_frd(s.p[0], s.q[0], s.v[0], s.w[0], body))
        us, ms = int(seconds_to_microseconds(snap.t)), int(seconds_to_milliseconds(snap.t))
        for m in due:
            self._last_sent[m] = now
            if m == mavlink.MAVLINK_MSG_ID_ODOMETRY:
                nan = [math.nan] + [0.0] * 20
                conn.mav.odometry_send(us, mavlink.MAV_FRAME_LOCAL_NED, VELOCITY_FRAMES[self.config.velocity_frame],
                                       *p, q, *v, *w, nan, nan, 0, mavlink.MAV_ESTIMATOR_TYPE_AUTOPILOT)
            elif m == mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED:
                v_ned = state_enu_flu_to_ned_frd(s.p[0], s.q[0], s.v[0], s.w[0])[2].tolist() if body else v
                conn.mav.local_position_ned_send(ms, *p, *v_ned)
            elif m == mavlink.MAVLINK_MSG_ID_ATTITUDE_QUATERNION:
                conn.mav.attitude_quaternion_send(ms, *q, *w)
            elif m == mavlink.MAVLINK_MSG_ID_HIGHRES_IMU:
                acc = flu_to_frd(snap.specific_force).tolist()
                conn.mav.highres_imu_send(us, *acc, *w, 0.0, 0.0, 0.0, 1013.0, 0.0, 0.0, 25.0, 0b111111)
            elif m == mavlink.MAVLINK_MSG_ID_SYS_STATUS:
                mv = int(round(volts_to_millivolts(self._faults.reported_vbat(float(s.vbat[0])))))
                conn.mav.sys_status_send(0, 0, 0, 0, mv, -1, -1, 0, 0, 0, 0, 0, 0)
            elif m == mavlink.MAVLINK_MSG_ID_EXTENDED_SYS_STATE:
                landed = mavlink.MAV_LANDED_STATE_ON_GROUND if self._c.landed else mavlink.MAV_LANDED_STATE_IN_AIR
                conn.mav.extended_sys_state_send(mavlink.MAV_VTOL_STATE_UNDEFINED, landed)

    def _on_message(self, msg) -> None:
        src = (msg.get_srcSystem(), msg.get_srcComponent())
        if src == (AUTOPILOT_SYSID, AUTOPILOT_COMPID):
            return  # PX4 ignores traffic that carries its own ids
        kind = msg.get_type()
        if kind == "HEARTBEAT" and src not in self._peers:
            self._peers.add(src)
            self._event(f"heartbeat from {src[0]}/{src[1]}: type {msg.type}, autopilot {msg.autopilot}")
        elif kind == "SET_ATTITUDE_TARGET" and msg.target_system in (0, AUTOPILOT_SYSID):
            self._on_setpoint(msg)
        elif kind == "COMMAND_LONG" and msg.target_system in (0, AUTOPILOT_SYSID) \
                and msg.target_component in (0, AUTOPILOT_COMPID):
            result = self._on_command(msg)
            self.conn.mav.command_ack_send(msg.command, result, 0, 0, src[0], src[1])
            self._event(f"command {msg.command} from {src[0]}/{src[1]}: {result_name(result)}")
        elif kind == "PARAM_REQUEST_READ" and msg.target_system in (0, AUTOPILOT_SYSID):
            params = self.params()
            names = list(params)
            name = names[msg.param_index] if 0 <= msg.param_index < len(names) else msg.param_id
            if name in params:
                self.conn.mav.param_value_send(name.encode(), float(params[name]), mavlink.MAV_PARAM_TYPE_REAL32,
                                               len(names), names.index(name))

    def _on_setpoint(self, msg) -> None:
        mask = msg.type_mask
        if not (mask & BODY_RATE_TYPE_MASK) or mask & (_RATES_IGNORED | _THRUST_IGNORED):
            self._event(f"ignored SET_ATTITUDE_TARGET type_mask {mask} (px4-sim flies body rates, mask 128)")
            return
        rates = (msg.body_roll_rate, msg.body_pitch_rate, msg.body_yaw_rate)
        if not finite(*rates, msg.thrust):  # PX4 drops non-finite setpoints
            self.worker.reject("non_finite", f"SET_ATTITUDE_TARGET rates {rates} thrust {msg.thrust}")
            return
        flu = tuple(frd_to_flu(torch.tensor(rates, dtype=torch.float64)).tolist())
        now = time.monotonic()
        with self._lock:
            c = self._c
            if now - c.last_setpoint > 1.0 / _MIN_STREAM_HZ:
                c.stream_start = now
            c.last_setpoint = now
            c.setpoints += 1
            c.setpoint = (min(max(float(msg.thrust), 0.0), 1.0), flu)
            flying = c.armed and c.setpoint[0] > 0.0
        if flying:
            self._faults.took_off()

    def _stream_time(self, now: float) -> float:
        """For how long setpoints have streamed at > 2 Hz until now (0 if the stream is not live)."""
        c = self._c
        return now - c.stream_start if now - c.last_setpoint <= 1.0 / _MIN_STREAM_HZ else 0.0

    def _on_command(self, msg) -> int:
        now = time.monotonic()
        snap = self.realtime.snapshot()
        cmd, p = msg.command, (msg.param1, msg.param2, msg.param3)
        if cmd != mavlink.MAV_CMD_NAV_LAND and not finite(*p):  # the parameters every other command reads
            self.worker.reject("non_finite", f"COMMAND_LONG {cmd} parameters {p}: DENIED")
            return mavlink.MAV_RESULT_DENIED
        with self._lock:
            c = self._c
            if cmd == mavlink.MAV_CMD_SET_MESSAGE_INTERVAL:
                mid, interval = int(p[0]), p[1]
                if mid not in STREAMS or (mid == mavlink.MAVLINK_MSG_ID_ODOMETRY and not self.config.odometry):
                    return mavlink.MAV_RESULT_UNSUPPORTED
                if interval < 0 or (interval == 0 and mid not in DEFAULT_STREAMS):
                    c.streams.pop(mid, None)
                else:
                    c.streams[mid] = 1.0 if interval == 0 else max(microseconds_to_seconds(interval), self.sim.dt)
                return mavlink.MAV_RESULT_ACCEPTED
            if cmd == mavlink.MAV_CMD_DO_SET_MODE:
                main, sub = int(p[1]), int(p[2])
                if not int(p[0]) & mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
                    return mavlink.MAV_RESULT_DENIED
                if main == MAIN_OFFBOARD:
                    streamed = self._stream_time(now)
                    if streamed < self.config.offboard_stream_required:
                        self._event(f"Offboard denied: setpoints {streamed:.1f} s < "
                                    f"{self.config.offboard_stream_required:g} s", mavlink.MAV_SEVERITY_WARNING)
                        return mavlink.MAV_RESULT_TEMPORARILY_REJECTED
                    self._set_mode(MODE_OFFBOARD, snap.state.p[0], now)
                    return mavlink.MAV_RESULT_ACCEPTED
                if main == MAIN_AUTO and sub in (SUB_LAND, SUB_LOITER):
                    self._set_mode(MODE_LAND if sub == SUB_LAND else MODE_HOLD, snap.state.p[0], now)
                    return mavlink.MAV_RESULT_ACCEPTED
                self._event(f"px4-sim does not simulate mode {main}/{sub}", mavlink.MAV_SEVERITY_WARNING)
                return mavlink.MAV_RESULT_UNSUPPORTED
            if cmd == mavlink.MAV_CMD_NAV_LAND:
                self._set_mode(MODE_LAND, snap.state.p[0], now)
                return mavlink.MAV_RESULT_ACCEPTED
            if cmd == mavlink.MAV_CMD_COMPONENT_ARM_DISARM:
                return self._arm_disarm(p[0] > 0.5, int(p[1]) == FORCE_ARM_DISARM, now)
        return mavlink.MAV_RESULT_UNSUPPORTED

    def _arm_disarm(self, arm: bool, force: bool, now: float) -> int:
        c = self._c
        if arm == c.armed:
            return mavlink.MAV_RESULT_ACCEPTED
        if not arm:
            if not c.landed and not force:
                self._event("Disarming denied: not landed", mavlink.MAV_SEVERITY_CRITICAL)
                return mavlink.MAV_RESULT_TEMPORARILY_REJECTED
            self._disarm("Disarmed by external command" if not force else "Disarmed by forced external command")
            return mavlink.MAV_RESULT_ACCEPTED
        if not force:
            if not c.landed:
                self._event("Arming denied: vehicle not landed", mavlink.MAV_SEVERITY_CRITICAL)
                return mavlink.MAV_RESULT_DENIED
            if c.mode == MODE_OFFBOARD and self._stream_time(now) <= 0.0:
                self._event("Arming denied: no offboard setpoints", mavlink.MAV_SEVERITY_CRITICAL)
                return mavlink.MAV_RESULT_TEMPORARILY_REJECTED
        c.armed, c.armed_at, c.took_off = True, now, False
        self._event(f"Armed by external command in {px4_mode_name(c.mode)}", mavlink.MAV_SEVERITY_INFO)
        return mavlink.MAV_RESULT_ACCEPTED
