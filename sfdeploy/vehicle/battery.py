"""The battery reading a link maps thrust with: measured, and plausible for the vehicle, or refused.

Both hardware links (Crazyflie and PX4) turn thrust in N into their native command at the measured
battery voltage. A missing, 0 V or out-of-range reading means a broken sensor or a dying battery: a
voltage-compensated thrust map would turn it into full thrust (or a nominal voltage into the wrong
thrust), so it is refused, never replaced by the nominal voltage.
"""

from __future__ import annotations

import math

from ..errors import SafetyStop
from .model import VehicleModel


def check_battery(vbat: float | None, vehicle: VehicleModel) -> float:
    """The measured battery voltage (V) if it is plausible for ``vehicle``; raises SafetyStop otherwise."""
    lo, hi = vehicle.battery_range
    if vbat is None or not math.isfinite(vbat) or not lo <= vbat <= hi:
        shown = "none" if vbat is None else f"{vbat:.2f} V"
        raise SafetyStop(f"implausible battery reading {shown} (expected {lo}..{hi} V): refusing to map thrust")
    return float(vbat)
