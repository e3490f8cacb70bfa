"""The 100 Hz control loop: the same code for the in-process simulator, the Crazyflie and PX4.

Each period: read the newest state -> safety checks -> controller -> command
check -> send -> log row. Real links are paced to the wall clock (absolute
deadlines, so jitter does not accumulate); the in-process simulator runs as
fast as it can. Whatever ends the flight (the plan finishing, a safety stop,
Ctrl-C, a link error or any exception) the stop command goes out in that same
period, the link is closed and the log is flushed.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
import torch

from ..control.base import Controller
from ..errors import LinkError, SafetyStop
from ..links.base import Link, StateSample
from ..logs.flight_log import FlightLogWriter
from ..trajectories.plan import FlightPlan
from ..types import CTBR
from .safety import SafetyMonitor


@dataclass
class LoopStats:
    """Timing of the loop (s): periods between iterations and state-to-command latencies."""

    periods: list[float] = field(default_factory=list)
    latencies: list[float] = field(default_factory=list)
    deadline_misses: int = 0

    def summary(self) -> dict[str, float]:
        if not self.periods:
            return {}
        per = np.asarray(self.periods) * 1e3
        lat = np.asarray(self.latencies) * 1e3 if self.latencies else np.zeros(1)
        return {"period_p50_ms": float(np.percentile(per, 50)), "period_p99_ms": float(np.percentile(per, 99)),
                "period_max_ms": float(per.max()), "deadline_misses": self.deadline_misses,
                "latency_p50_ms": float(np.percentile(lat, 50)), "latency_p99_ms": float(np.percentile(lat, 99))}


TickCallback = Callable[[int, float, Link, LoopStats], None]
"""Called after every period with (step, plan time s, link, loop stats), e.g. for a live status line."""


@dataclass
class FlightResult:
    completed: bool  # the whole plan was flown
    reason: str  # why the flight ended
    steps: int
    log_path: str
    stats: LoopStats
    error: BaseException | None = None  # an unexpected exception, after the vehicle was stopped


def _row(t: float, sample: StateSample, ref: torch.Tensor, cmd: CTBR) -> dict[str, float]:
    s = sample.state
    p, v, q, w = s.p[0].tolist(), s.v[0].tolist(), s.q[0].tolist(), s.w[0].tolist()
    r = ref.tolist()
    c = cmd.as_tensor()[0].tolist()
    row = dict(t=t, x=p[0], y=p[1], z=p[2], vx=v[0], vy=v[1], vz=v[2], qw=q[0], qx=q[1], qy=q[2], qz=q[3],
               wx=w[0], wy=w[1], wz=w[2], ref_x=r[0], ref_y=r[1], ref_z=r[2],
               cmd_thrust=c[0], cmd_wx=c[1], cmd_wy=c[2], cmd_wz=c[3], t_host=sample.t_host, t_vehicle=sample.t_vehicle)
    row.update(sample.extras)
    return row


def run_flight(link: Link, controller: Controller, plan: FlightPlan, writer: FlightLogWriter, monitor: SafetyMonitor,
               period: float = 0.01, on_tick: TickCallback | None = None,
               connect: bool = True) -> FlightResult:
    """Fly ``plan`` with ``controller`` over ``link``, logging every period to ``writer``.

    ``on_tick(step, plan_time, link, stats)`` is called after each period (live status display).
    """
    stats = LoopStats()
    steps = 0
    n_steps = int(math.ceil(plan.duration / period - 1e-9))
    reason, completed, error = "plan complete", False, None
    try:
        if connect:
            link.connect()
        controller.reset(1)
        t0 = time.perf_counter()
        last = None
        for k in range(n_steps):
            now = time.perf_counter()
            if last is not None:
                stats.periods.append(now - last)
            last = now
            t = k * period
            sample = link.read_state()
            monitor.check_state(sample, now - t0)
            cmd = controller.act(sample.state, plan, torch.tensor([t], dtype=torch.float64))
            monitor.check_command(cmd)
            link.send(cmd)
            stats.latencies.append(time.perf_counter() - now)
            writer.write(_row(t, sample, plan.position(torch.tensor([t]))[0], cmd))
            steps = k + 1
            if on_tick is not None:
                on_tick(k, t, link, stats)
            if link.realtime:
                deadline = t0 + (k + 1) * period
                slack = deadline - time.perf_counter()
                if slack > 0:
                    time.sleep(slack)
                else:
                    stats.deadline_misses += 1
        completed = True
    except KeyboardInterrupt:
        reason = "Ctrl-C: stopped by the operator"
    except SafetyStop as e:
        reason = f"safety stop: {e}"
    except LinkError as e:
        reason = f"link error: {e}"
    except Exception as e:  # any other failure still stops the vehicle first
        reason = f"exception: {type(e).__name__}: {e}"
        error = e
    finally:
        try:
            link.stop_motors()
        finally:
            link.close()
            summary = {"completed": completed, "reason": reason, "steps": steps, **stats.summary()}
            writer.close(summary)
    return FlightResult(completed, reason, steps, str(writer.path), stats, error)
