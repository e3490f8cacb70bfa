"""Decoding of the generic commander (port 7) and high-level commander (port 8) packets.

Layouts and meanings are those of crazyflie-firmware ``crtp_commander_generic.c`` and
``crtp_commander_high_level.c`` as cflib 0.1.34 sends them (protocol version 12); every
unit and sign conversion into :class:`~sfdeploy.sim.firmware_setpoint.Setpoint` (SI, FLU)
happens here, once:

- angles and rates arrive in degrees; the firmware's legacy pitch is nose-up positive, so
  FLU pitch = -pitch (and the pitch rate likewise);
- yaw rates: the current types (velocity world 8, z-distance 9, hover 10) take ``yawrate``
  counter-clockwise positive (cflib's ``turn_left`` sends +rate); the legacy types 1, 2, 4, 5
  negate it, as the firmware does;
- the full-state setpoint packs mm, mm/s, mm/s^2, a compressed quaternion (``quatcompress.h``)
  and rates in milliradian/s.

A type the simulated firmware does not fly raises :class:`Unsupported` with the console line to print.
"""

from __future__ import annotations

import math
from collections.abc import Callable

from ..sim.firmware_setpoint import Mode, Setpoint
from ..sim.high_level import ENOEXEC, HighLevelCommander
from ..units import deg_to_rad, milli_to_si
from .crtp import unpack_finite


class Unsupported(Exception):
    """A packet the simulated firmware does not act on; ``str()`` is the console line."""


GENERIC_NAMES = {0: "stop", 1: "velocity world (legacy)", 2: "z-distance (legacy)", 3: "CPPM emulation",
                 4: "altitude hold", 5: "hover (legacy)", 6: "full state", 7: "position", 8: "velocity world",
                 9: "z-distance", 10: "hover", 11: "manual"}
LEGACY_YAW_TYPES = (1, 2, 4, 5)


def _rad(deg: float) -> float:
    return float(deg_to_rad(deg))


def quat_decompress(comp: int) -> tuple[float, float, float, float]:
    """The firmware's quatdecompress: a 32-bit compressed quaternion -> (w, x, y, z).

    The largest component's index (x, y, z, w order) is in the top 2 bits; the other three follow
    as 10 bits each (sign bit, 9-bit magnitude scaled by 1/sqrt(2)), the last component lowest."""
    mask = (1 << 9) - 1
    largest = comp >> 30
    q = [0.0, 0.0, 0.0, 0.0]  # x, y, z, w
    for i in (3, 2, 1, 0):
        if i == largest:
            continue
        mag, neg = comp & mask, (comp >> 9) & 1
        comp >>= 10
        q[i] = (-1.0 if neg else 1.0) * math.sqrt(0.5) * mag / mask
    q[largest] = math.sqrt(max(0.0, 1.0 - sum(v * v for i, v in enumerate(q) if i != largest)))
    return q[3], q[0], q[1], q[2]


def decode_generic(kind: int, payload: bytes) -> Setpoint:
    """A generic setpoint of type ``kind`` (its bytes after the type byte) -> Setpoint.

    Types 0 (stop) and 11 (manual) are the commander's own calls; raises Unsupported for the others it does not fly.
    """
    name = GENERIC_NAMES.get(kind, f"type {kind}")
    yaw_sign = -1.0 if kind in LEGACY_YAW_TYPES else 1.0
    if kind in (1, 8):
        vx, vy, vz, yawrate = unpack_finite("<ffff", payload[:16])
        return Setpoint(mode_x=Mode.VELOCITY, mode_y=Mode.VELOCITY, mode_z=Mode.VELOCITY, mode_yaw=Mode.VELOCITY,
                        velocity=(vx, vy, vz), attitude_rate=(0.0, 0.0, yaw_sign * _rad(yawrate)), source=name)
    if kind in (2, 9, 4):
        roll, pitch, yawrate, z = unpack_finite("<ffff", payload[:16])
        z_mode = Mode.VELOCITY if kind == 4 else Mode.ABS
        return Setpoint(mode_z=z_mode, mode_roll=Mode.ABS, mode_pitch=Mode.ABS, mode_yaw=Mode.VELOCITY,
                        position=(0.0, 0.0, z if z_mode == Mode.ABS else 0.0),
                        velocity=(0.0, 0.0, z if z_mode == Mode.VELOCITY else 0.0),
                        attitude=(_rad(roll), -_rad(pitch), 0.0), attitude_rate=(0.0, 0.0, yaw_sign * _rad(yawrate)),
                        source=name)
    if kind in (5, 10):
        vx, vy, yawrate, z = unpack_finite("<ffff", payload[:16])
        return Setpoint(mode_x=Mode.VELOCITY, mode_y=Mode.VELOCITY, mode_z=Mode.ABS, mode_yaw=Mode.VELOCITY,
                        position=(0.0, 0.0, z), velocity=(vx, vy, 0.0), velocity_body=True,
                        attitude_rate=(0.0, 0.0, yaw_sign * _rad(yawrate)), source=name)
    if kind == 6:
        v = unpack_finite("<hhhhhhhhhIhhh", payload[:28])
        rates = milli_to_si(v[10:13])
        return Setpoint(mode_x=Mode.ABS, mode_y=Mode.ABS, mode_z=Mode.ABS, mode_quat=Mode.ABS,
                        position=milli_to_si(v[0:3]), velocity=milli_to_si(v[3:6]),
                        acceleration=milli_to_si(v[6:9]), quat=quat_decompress(v[9]),
                        attitude_rate=(rates[0], -rates[1], rates[2]), source=name)
    if kind == 7:
        x, y, z, yaw = unpack_finite("<ffff", payload[:16])
        return Setpoint(mode_x=Mode.ABS, mode_y=Mode.ABS, mode_z=Mode.ABS, mode_yaw=Mode.ABS, position=(x, y, z),
                        attitude=(0.0, 0.0, _rad(yaw)), source=name)
    raise Unsupported(f"CMD: generic setpoint {name} is not supported by the simulated firmware; ignored")


HL_NAMES = {0: "set group mask", 1: "takeoff (v1)", 2: "land (v1)", 3: "stop", 4: "go_to", 5: "start_trajectory",
            6: "define_trajectory", 7: "takeoff", 8: "land", 9: "takeoff with velocity", 10: "land with velocity",
            11: "spiral", 12: "go_to", 13: "start_trajectory"}


def handle_high_level(hl: HighLevelCommander, data: bytes, param: Callable[[str], float]) -> int:
    """Apply one high-level commander packet (port 8, channel 0); returns the firmware's result code.

    Raises Unsupported for commands the simulated firmware does not model.
    """
    cmd, body = data[0], data[1:]
    if cmd == 0:
        hl.group_mask = body[0]
        return 0
    if cmd in (1, 2):  # deprecated: height, duration; yaw 0
        group, height, duration = unpack_finite("<Bff", body[:9])
        fn = hl.takeoff if cmd == 1 else hl.land
        return fn(group, height, 0.0, False, duration)
    if cmd in (7, 8):
        group, height, yaw, use_current_yaw, duration = unpack_finite("<Bff?f", body[:14])
        fn = hl.takeoff if cmd == 7 else hl.land
        return fn(group, height, yaw, use_current_yaw, duration)
    if cmd in (9, 10):
        group, height, relative, yaw, use_current_yaw, velocity = unpack_finite("<Bf?f?f", body[:15])
        if cmd == 9:
            return hl.takeoff_with_velocity(group, height, relative, yaw, use_current_yaw, velocity,
                                            float(param("hlCommander.vtoff")))
        return hl.land_with_velocity(group, height, relative, yaw, use_current_yaw, velocity,
                                     float(param("hlCommander.vland")))
    if cmd == 3:
        return hl.stop_command(body[0])
    if cmd == 4:
        group, relative, x, y, z, yaw, duration = unpack_finite("<BBfffff", body[:22])
        return hl.go_to(group, bool(relative), False, (x, y, z), yaw, duration)
    if cmd == 12:
        group, relative, linear, x, y, z, yaw, duration = unpack_finite("<BBBfffff", body[:23])
        return hl.go_to(group, bool(relative), bool(linear), (x, y, z), yaw, duration)
    if cmd == 5:
        group, relative, reversed_, ident, timescale = unpack_finite("<BBBBf", body[:8])
        return hl.start_trajectory(group, bool(relative), False, bool(reversed_), ident, timescale)
    if cmd == 13:
        group, relative, relative_yaw, reversed_, ident, timescale = unpack_finite("<BBBBBf", body[:9])
        return hl.start_trajectory(group, bool(relative), bool(relative_yaw), bool(reversed_), ident, timescale)
    if cmd == 6:
        ident, location, kind, offset, n_pieces = unpack_finite("<BBBIB", body[:8])
        return hl.define_trajectory(ident, location, kind, offset, n_pieces)
    name = HL_NAMES.get(cmd, f"command {cmd}")
    raise Unsupported(f"HL: high-level {name} is not supported by the simulated firmware; ignored (error {ENOEXEC})")
