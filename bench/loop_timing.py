"""Radio loop timing: the 100 Hz flight loop over cflib's UDP driver against `sfdeploy sim-server`.

Starts ``sfdeploy sim-server`` in a subprocess on a free loopback port, connects a
``CrazyflieLink`` and flies the released policy for ``--cycles`` control periods
(take-off, hover, the slow figure-eight, hover, landing), then reports the
control period p50/p99/max, the p99 period jitter |period - 10 ms|, deadline
misses and the state-to-command latency (state read -> setpoint handed to
cflib) p50/p99, with the machine's load average. ``--write`` puts the table in
the ``## Radio loop timing`` section of docs/benchmarks.md.

    python bench/loop_timing.py [--cycles 3000] [--write]
"""

from __future__ import annotations

import argparse
import datetime
import os
import re
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import torch

ROOT = Path(__file__).resolve().parents[1]
SECTION = "## Radio loop timing"


def free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def run(cycles: int) -> dict:
    from sfdeploy.control import PolicyController
    from sfdeploy.crazyflie.link import CrazyflieLink
    from sfdeploy.flight.loop import run_flight
    from sfdeploy.flight.safety import SafetyConfig, SafetyMonitor
    from sfdeploy.logs.flight_log import FlightLogWriter
    from sfdeploy.paths import DEFAULT_POLICY, DEFAULT_VEHICLE
    from sfdeploy.policy import load_policy
    from sfdeploy.trajectories import FlightPlan, make_trajectory
    from sfdeploy.vehicle import load_vehicle

    torch.set_num_threads(1)
    vehicle = load_vehicle(DEFAULT_VEHICLE)
    controller = PolicyController(load_policy(DEFAULT_POLICY))
    period = controller.control_period
    port = free_port()
    server = subprocess.Popen([sys.executable, "-m", "sfdeploy.cli.main", "sim-server", "--port", str(port), "--quiet"],
                              stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    try:
        server.stdout.readline()
        with tempfile.TemporaryDirectory() as tmp:
            link = CrazyflieLink(f"udp://127.0.0.1:{port}", vehicle, cache_dir=Path(tmp) / "cache")
            t0 = time.perf_counter()
            link.connect()
            connect_s = time.perf_counter() - t0
            fixed = 2.5 + 2 * 1.5 + 2.5
            track = make_trajectory("figure8", "slow", laps=max(0.1, (cycles * period - fixed) / 15.0))
            origin = link.read_state().state.p[0]
            plan = FlightPlan(track, origin=origin, takeoff_time=2.5, hover_time=1.5, land_time=2.5)
            writer = FlightLogWriter(Path(tmp) / "flight.csv", extra_columns=link.extra_columns)
            load_before = os.getloadavg()[0]
            result = run_flight(link, controller, plan, writer, SafetyMonitor(SafetyConfig(), period), period,
                                connect=False)
            load_after = os.getloadavg()[0]
    finally:
        server.terminate()
        server.wait(10)
    per = np.asarray(result.stats.periods) * 1e3
    lat = np.asarray(result.stats.latencies) * 1e3
    return {"cycles": result.steps, "completed": result.completed, "reason": result.reason,
            "connect_s": connect_s, "period_p50_ms": float(np.percentile(per, 50)),
            "period_p99_ms": float(np.percentile(per, 99)), "period_max_ms": float(per.max()),
            "jitter_p99_ms": float(np.percentile(np.abs(per - period * 1e3), 99)),
            "deadline_misses": result.stats.deadline_misses,
            "latency_p50_ms": float(np.percentile(lat, 50)), "latency_p99_ms": float(np.percentile(lat, 99)),
            "load": (load_before + load_after) / 2}


def table(r: dict) -> str:
    date = datetime.date.today().isoformat()
    return "\n".join([
        SECTION, "",
        f"`python bench/loop_timing.py --cycles {r['cycles']}`: the 100 Hz flight loop (released policy, take-off, "
        "slow figure-eight, landing) over cflib's UDP driver against `sfdeploy sim-server` in another process "
        f"(2-core AMD EPYC VM, torch {torch.__version__} CPU, {date}; load average {r['load']:.1f} while it ran; "
        f"connect {r['connect_s']:.2f} s). State-to-command latency: state read -> setpoint handed to cflib.", "",
        "| cycles | period p50 (ms) | period p99 (ms) | period max (ms) | jitter p99 (ms) | deadline misses "
        "| latency p50 (ms) | latency p99 (ms) |",
        "|---|---|---|---|---|---|---|---|",
        f"| {r['cycles']} | {r['period_p50_ms']:.3f} | {r['period_p99_ms']:.3f} | {r['period_max_ms']:.2f} "
        f"| {r['jitter_p99_ms']:.3f} | {r['deadline_misses']} | {r['latency_p50_ms']:.2f} | {r['latency_p99_ms']:.2f} |",
        "", f"Flight: {'completed' if r['completed'] else 'stopped: ' + r['reason']}.", ""])


def write_section(text: str) -> None:
    path = ROOT / "docs" / "benchmarks.md"
    old = path.read_text() if path.exists() else "# Benchmarks\n"
    pattern = re.compile(rf"^{re.escape(SECTION)}\n.*?(?=^## |\Z)", re.S | re.M)
    new = pattern.sub(text + "\n", old) if pattern.search(old) else old.rstrip("\n") + "\n\n" + text
    path.write_text(new)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cycles", type=int, default=3000)
    ap.add_argument("--write", action="store_true", help="write the result to docs/benchmarks.md")
    args = ap.parse_args()
    r = run(args.cycles)
    text = table(r)
    print(text)
    if args.write:
        write_section(text)
        print("written to docs/benchmarks.md")


if __name__ == "__main__":
    main()
