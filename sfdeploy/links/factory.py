"""Open a link from a URI: ``sim`` (in-process simulator), ``radio://``/``udp://`` (Crazyflie), ``mavlink:`` (PX4)."""

from __future__ import annotations

from ..errors import InputError
from ..vehicle import VehicleModel
from .base import Link


def open_link(uri: str, *, vehicle: VehicleModel, calibration: VehicleModel | None = None, effects: dict | None = None,
              seed: int = 0, rate_hz: float | None = None, on_ground: bool = False, **options) -> Link:
    """Build (not yet connect) the link named by ``uri``.

    vehicle: for ``sim`` the vehicle that really flies; for hardware the calibrated model of the vehicle.
    calibration: for ``sim`` the model the link believes when turning N into commands (default: vehicle).
    """
    if options.get("mavlink_key") is not None and not uri.startswith("mavlink:"):
        raise InputError(f"--mavlink-key signs MAVLink; --link {uri!r} is not a mavlink: link")
    if uri == "sim":
        from .sim_link import SimLink

        return SimLink(vehicle, calibration, effects=effects, seed=seed, rate_hz=rate_hz, on_ground=on_ground)
    if uri.startswith(("radio://", "udp://")):
        from ..crazyflie.link import CrazyflieLink

        keys = ("param_sets", "state_source", "mocap", "cache_dir")
        return CrazyflieLink(uri, calibration or vehicle, **{k: options[k] for k in keys if k in options})
    if uri.startswith("mavlink:"):
        from ..px4.link import Px4Link
        from ..px4.mavlink_io import signing_key

        passphrase = options.get("mavlink_key")
        return Px4Link(uri.removeprefix("mavlink:"), calibration or vehicle,
                       key=None if passphrase is None else signing_key(passphrase))
    raise InputError(f"--link {uri!r}: unknown link (use 'sim', radio://..., udp://... or mavlink:udpin:HOST:PORT)")
