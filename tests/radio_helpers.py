"""Helpers for the Crazyflie radio tests: fly the real loop over cflib against an in-process simulated peer."""

from __future__ import annotations

import threading
import time
from pathlib import Path

from sfdeploy.crazyflie.link import CrazyflieLink
from sfdeploy.crazyflie.sim_peer import FaultConfig, SimCrazyflie
from sfdeploy.flight.safety import SafetyConfig
from sfdeploy.flight.session import FlyOptions, FlySummary, fly
from sfdeploy.trajectories import make_trajectory
from sfdeploy.types import CTBR

CFLIB_THREADS = ("UdpReceiveThread", "IncomingPacketHandlerThread", "ParamUpdaterThread", "ping_thread",
                 "sfdeploy-mocap", "sfdeploy-cflib-close")


def start_peer(vehicle, **faults) -> SimCrazyflie:
    """A simulated Crazyflie on a free loopback port, started."""
    return SimCrazyflie(vehicle, port=0, faults=FaultConfig(**faults)).start()


class Inject:
    """Wraps a controller; from step ``at`` on, ``fn(cmd, step)`` replaces its command (or raises)."""

    def __init__(self, inner, at: int, fn):
        self.inner, self.at, self.fn = inner, at, fn
        self.name, self.control_period = inner.name, inner.control_period
        self.k = 0

    def reset(self, batch_size: int) -> None:
        self.inner.reset(batch_size)
        self.k = 0

    def act(self, state, traj, t) -> CTBR:
        cmd = self.inner.act(state, traj, t)
        self.k += 1
        return self.fn(cmd, self.k) if self.k >= self.at else cmd


class Ticks:
    """Records the wall-clock time (time.time()) at the end of every loop period."""

    def __init__(self):
        self.times: list[float] = []

    def __call__(self, step, t, link, stats) -> None:
        self.times.append(time.time())


def fly_over_peer(peer: SimCrazyflie, vehicle, controller, tmp_path: Path, cache_dir: Path, *, speed="normal",
                  laps=1.0, safety: SafetyConfig | None = None, **link_options) -> tuple[FlySummary, CrazyflieLink, Ticks]:
    """Connect a CrazyflieLink to ``peer`` and fly one figure-eight plan with the normal session."""
    link = CrazyflieLink(peer.uri, vehicle, cache_dir=cache_dir, **link_options)
    ticks = Ticks()
    safety = safety or SafetyConfig(battery_range=vehicle.battery_range)
    summary = fly(link, controller, make_trajectory("figure8", speed, laps=laps),
                  FlyOptions(out_dir=tmp_path, name="flight", plot=False), safety, {"test": True}, on_tick=ticks)
    return summary, link, ticks


def leftover_threads() -> list[str]:
    """Names of cflib/sfdeploy link threads still alive (after a short grace period)."""
    deadline = time.monotonic() + 1.5
    while True:
        alive = [t.name for t in threading.enumerate() if t.name.startswith(CFLIB_THREADS)]
        if not alive or time.monotonic() > deadline:
            return alive
        time.sleep(0.05)
