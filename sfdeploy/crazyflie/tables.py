"""The simulated firmware's parameter table and log-variable table (what its TOCs list).

Names, types and units follow the stock Crazyflie firmware: ``gyro.*`` in
deg/s, ``acc.*`` in g, ``pm.vbat`` in V, ``stateEstimate.*`` in m, m/s and a
unit quaternion, ``kalman.varP*`` in m^2. ``motor.m1..m4`` (PWM counts, 0..65535) and
``rpm.m1..m4`` are in the firmware's motor order M1..M4 (see :mod:`.motors`);
``ctrltarget.x/y/z`` (m) is the position of the setpoint being flown.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

from ..units import fraction_to_pwm, mps2_to_g, rad_s_to_rpm, rad_to_deg, volts_to_millivolts
from ..vehicle import VehicleModel
from . import crtp


@dataclass
class ParamEntry:
    group: str
    name: str
    type_name: str  # a crtp.PARAM_TYPES name
    value: float
    read_only: bool = False

    @property
    def full_name(self) -> str:
        return f"{self.group}.{self.name}"

    @property
    def type_byte(self) -> int:
        return crtp.PARAM_TYPE_CODES[self.type_name] | (crtp.PARAM_READ_ONLY if self.read_only else 0)

    @property
    def fmt(self) -> str:
        return crtp.PARAM_TYPES[crtp.PARAM_TYPE_CODES[self.type_name]][1]


def firmware_params(vehicle: VehicleModel) -> list[ParamEntry]:
    """The parameter table, with the rate gains of ``vehicle``'s onboard controller."""
    rc = vehicle.rate_controller
    out = [
        ParamEntry("flightmode", "stabModeRoll", "uint8", 1), ParamEntry("flightmode", "stabModePitch", "uint8", 1),
        ParamEntry("flightmode", "stabModeYaw", "uint8", 0),
        ParamEntry("stabilizer", "estimator", "uint8", 2), ParamEntry("stabilizer", "controller", "uint8", 1),
        ParamEntry("stabilizer", "stop", "uint8", 0),
        ParamEntry("commander", "enHighLevel", "uint8", 0),
    ]
    for i, axis in enumerate(("roll", "pitch", "yaw")):
        out += [ParamEntry("pid_rate", f"{axis}_kp", "float", rc.kp[i]),
                ParamEntry("pid_rate", f"{axis}_ki", "float", rc.ki[i]),
                ParamEntry("pid_rate", f"{axis}_kd", "float", rc.kd[i])]
    for axis, (kp, ki, kd) in {"roll": (6.0, 3.0, 0.0), "pitch": (6.0, 3.0, 0.0), "yaw": (6.0, 1.0, 0.35)}.items():
        out += [ParamEntry("pid_attitude", f"{axis}_kp", "float", kp),
                ParamEntry("pid_attitude", f"{axis}_ki", "float", ki),
                ParamEntry("pid_attitude", f"{axis}_kd", "float", kd),
                ParamEntry("pid_attitude", f"{axis}_kff", "float", 0.0)]
    out.append(ParamEntry("pid_attitude", "yawMaxDelta", "float", 0.0))
    out += _position_pid_params()
    out += [
        ParamEntry("kalman", "resetEstimation", "uint8", 0),
        ParamEntry("kalman", "initialX", "float", 0.0), ParamEntry("kalman", "initialY", "float", 0.0),
        ParamEntry("kalman", "initialZ", "float", 0.0), ParamEntry("kalman", "initialYaw", "float", 0.0),
        ParamEntry("kalman", "robustTdoa", "uint8", 0),
        ParamEntry("locSrv", "extPosStdDev", "float", 0.01), ParamEntry("locSrv", "extQuatStdDev", "float", 4.5e-3),
        ParamEntry("pm", "lowVoltage", "float", 3.2), ParamEntry("pm", "criticalLowVoltage", "float", 3.0),
        ParamEntry("firmware", "revision0", "uint32", 0x5F1F1F00, read_only=True),
        ParamEntry("firmware", "modified", "uint8", 0, read_only=True),
        ParamEntry("cpu", "flash", "uint16", 1024, read_only=True),
    ]
    return out


POSITION_PID_DEFAULTS: dict[str, tuple[float, float, float]] = {
    "posCtlPid.x": (2.0, 0.0, 0.0), "posCtlPid.y": (2.0, 0.0, 0.0), "posCtlPid.z": (2.0, 0.5, 0.0),
    "velCtlPid.vx": (25.0, 1.0, 0.0), "velCtlPid.vy": (25.0, 1.0, 0.0), "velCtlPid.vz": (25.0, 15.0, 0.0),
}
"""(kp, ki, kd) of the firmware position and velocity PIDs (platform_defaults_cf2.h; m/s per m, deg per m/s)."""


def _position_pid_params() -> list[ParamEntry]:
    """posCtlPid.*, velCtlPid.* and hlCommander.* with the stock CF2 defaults (see :mod:`sfdeploy.sim.pid_cascade`)."""
    out = []
    for prefix, gains in POSITION_PID_DEFAULTS.items():
        group, axis = prefix.split(".")
        kff = "KFF" if group == "velCtlPid" else "Kff"
        out += [ParamEntry(group, f"{axis}{k}", "float", g) for k, g in zip(("Kp", "Ki", "Kd", kff), (*gains, 0.0))]
    out += [ParamEntry("posCtlPid", "thrustBase", "uint16", 36000), ParamEntry("posCtlPid", "thrustMin", "uint16", 20000),
            ParamEntry("posCtlPid", "rLimit", "float", 20.0), ParamEntry("posCtlPid", "pLimit", "float", 20.0),
            ParamEntry("posCtlPid", "xVelMax", "float", 1.0), ParamEntry("posCtlPid", "yVelMax", "float", 1.0),
            ParamEntry("posCtlPid", "zVelMax", "float", 1.0),
            ParamEntry("hlCommander", "vtoff", "float", 0.5), ParamEntry("hlCommander", "vland", "float", 0.5),
            ParamEntry("hlCommander", "groupmask", "uint8", 0)]
    return out


@dataclass(frozen=True)
class Readout:
    """What the firmware can log at one instant (SI units, body FLU; see the module docstring)."""

    p: tuple[float, float, float]
    v: tuple[float, float, float]
    q: tuple[float, float, float, float]  # w, x, y, z
    w: tuple[float, float, float]  # rad/s
    specific_force: tuple[float, float, float]  # m/s^2
    motors: tuple[float, ...]  # command fractions, firmware order M1..M4
    rotor_speed: tuple[float, ...]  # rad/s, firmware order M1..M4
    vbat: float
    kalman_var: float
    extpose: tuple[float, ...]  # x, y, z, qx, qy, qz, qw of the last extpose (zeros before one)
    supervisor: int
    target: tuple[float, float, float] = (0.0, 0.0, 0.0)  # position of the setpoint being flown, m


@dataclass(frozen=True)
class LogVariable:
    group: str
    name: str
    type_name: str  # a crtp.LOG_TYPES name (the stored type)
    read: Callable[[Readout], float]

    @property
    def type_code(self) -> int:
        return crtp.LOG_TYPE_CODES[self.type_name]


def _vec(group: str, names: str, type_name: str, fn: Callable[[Readout, int], float]) -> list[LogVariable]:
    return [LogVariable(group, n, type_name, (lambda r, i=i: fn(r, i))) for i, n in enumerate(names.split())]


LOG_VARIABLES: list[LogVariable] = [
    *_vec("stateEstimate", "x y z", "float", lambda r, i: r.p[i]),
    *_vec("stateEstimate", "vx vy vz", "float", lambda r, i: r.v[i]),
    *_vec("stateEstimate", "qw qx qy qz", "float", lambda r, i: r.q[i]),
    *_vec("gyro", "x y z", "float", lambda r, i: float(rad_to_deg(r.w[i]))),
    *_vec("acc", "x y z", "float", lambda r, i: float(mps2_to_g(r.specific_force[i]))),
    *_vec("motor", "m1 m2 m3 m4", "uint16", lambda r, i: float(fraction_to_pwm(r.motors[i]))),
    *_vec("rpm", "m1 m2 m3 m4", "uint16", lambda r, i: float(rad_s_to_rpm(r.rotor_speed[i]))),
    LogVariable("pm", "vbat", "float", lambda r: r.vbat),
    LogVariable("pm", "vbatMV", "uint16", lambda r: volts_to_millivolts(r.vbat)),
    *_vec("kalman", "varPX varPY varPZ", "float", lambda r, i: r.kalman_var),
    *_vec("locSrv", "x y z qx qy qz qw", "float", lambda r, i: r.extpose[i]),
    LogVariable("supervisor", "info", "uint16", lambda r: float(r.supervisor)),
    *_vec("ctrltarget", "x y z", "float", lambda r, i: r.target[i]),
]
"""The log TOC, in TOC order (id = index)."""
