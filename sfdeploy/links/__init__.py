"""Links to vehicles behind one interface: the in-process simulator, Crazyflie (cflib), PX4 (MAVLink)."""

from .base import Link, StateSample
from .factory import open_link

__all__ = ["Link", "StateSample", "open_link"]
