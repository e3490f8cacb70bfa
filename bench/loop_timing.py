"""Radio loop timing: the 100 Hz flight loop over cflib's UDP driver against `sfdeploy sim-server`.

Starts ``sfdeploy sim-server`` in a subprocess on a free loopback port, connects a
``CrazyflieLink`` and flies the released policy for ``--cycles`` control periods
(take-off, hover, the slow figure-eight, hover, landing), then reports the
control period p50/p99/max, the p99 period jitter |period - 10 ms|, deadline
misses and the state-to-command latency (state read -> setpoint handed to
cflib) p50/p99, with the machine's load average and the loop's scheduling policy.
``--write`` puts the row in the ``## Radio loop timing`` section of docs/benchmarks.md
(one row per scheduling policy). On a busy host the CFS scheduler wakes the loop
milliseconds late; ``chrt -f 10`` (SCHED_FIFO, root) keeps it on time.

    python bench/loop_timing.py [--cycles 3000] [--peer-rate-hz 100] [--write]
    chrt -f 10 python bench/loop_timing.py --write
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


def run(cycles: int, peer_rate_hz: float) -> dict:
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
    server = subprocess.Popen([sys.executable, "-m", "sfdeploy.cli.main", "sim-server", "--port", str(port), "--quiet",
                               "--rate-hz", str(peer_rate_hz)],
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
            first = link.read_state()
            origin = first.state.p[0]
            cold_ms = []
            for _ in range(3):  # TorchScript optimises on its first calls: warm up before the clock starts
                t1 = time.perf_counter()
                controller.act(first.state, make_trajectory("figure8", "slow"), torch.zeros(1, dtype=torch.float64))
                cold_ms.append((time.perf_counter() - t1) * 1e3)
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
            "load": (load_before + load_after) / 2, "cold_act_ms": cold_ms, "peer_rate_hz": peer_rate_hz,
            "scheduler": scheduler_name()}


HEADER = ("| scheduler | load avg | cycles | period p50 (ms) | period p99 (ms) | period max (ms) | jitter p99 (ms) "
          "| deadline misses | latency p50 (ms) | latency p99 (ms) | flight |")


def scheduler_name() -> str:
    """The loop's Linux scheduling policy: ``CFS`` (normal) or ``SCHED_FIFO prio N`` (e.g. under ``chrt -f N``)."""
    policy = os.sched_getscheduler(0)
    if policy == os.SCHED_FIFO:
        return f"SCHED_FIFO prio {os.sched_getparam(0).sched_priority}"
    return "CFS" if policy == os.SCHED_OTHER else f"policy {policy}"


def row(r: dict) -> str:
    flight = "completed" if r["completed"] else "stopped: " + r["reason"].split(":")[1].strip()
    return (f"| {r['scheduler']} | {r['load']:.1f} | {r['cycles']} | {r['period_p50_ms']:.3f} | {r['period_p99_ms']:.3f} "
            f"| {r['period_max_ms']:.2f} | {r['jitter_p99_ms']:.3f} | {r['deadline_misses']} | {r['latency_p50_ms']:.2f} "
            f"| {r['latency_p99_ms']:.2f} | {flight} |")


def section(r: dict, rows: list[str]) -> str:
    date = datetime.date.today().isoformat()
    return "\n".join([
        SECTION, "",
        "`python bench/loop_timing.py` (and `chrt -f 10 python bench/loop_timing.py` for SCHED_FIFO): the 100 Hz "
        "flight loop (released policy, take-off, slow figure-eight, landing) over cflib's UDP driver against "
        f"`sfdeploy sim-server` in another process, its rate loop at {r['peer_rate_hz']:g} Hz (a real Crazyflie "
        f"computes on its own MCU). 2-core AMD EPYC VM, torch {torch.__version__} CPU, {date}; the load average is "
        "the machine's while the row was measured (other jobs running). Jitter: |period - 10 ms|. Latency: state "
        f"read -> setpoint handed to cflib. Connect (TOC download into a fresh cache, params, estimator converged) {r['connect_s']:.2f} s. "
        "The policy is warmed up before the clock starts: its first three calls took "
        f"{', '.join(f'{x:.0f}' for x in r['cold_act_ms'])} ms (TorchScript optimising itself).", "",
        HEADER, "|---|---|---|---|---|---|---|---|---|---|---|", *rows, ""])


def write_section(r: dict) -> None:
    """Put this run's row into the section, replacing the row of the same scheduler."""
    path = ROOT / "docs" / "benchmarks.md"
    old = path.read_text() if path.exists() else "# Benchmarks\n"
    pattern = re.compile(rf"^{re.escape(SECTION)}\n.*?(?=^## |\Z)", re.S | re.M)
    found = pattern.search(old)
    rows = [ln for ln in (found.group(0).splitlines() if found else [])
            if ln.startswith("| ") and not ln.startswith("| scheduler") and not ln.startswith(f"| {r['scheduler']} |")]
    text = section(r, sorted(rows + [row(r)]))
    new = pattern.sub(lambda _: text + "\n", old) if found else old.rstrip("\n") + "\n\n" + text
    path.write_text(new)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cycles", type=int, default=3000)
    ap.add_argument("--peer-rate-hz", type=float, default=100.0,
                    help="the simulated vehicle's rate loop (default 100 Hz: keeps the simulated firmware, which a "
                         "real Crazyflie runs on its own MCU, from eating the host's CPU; 500 as the firmware)")
    ap.add_argument("--write", action="store_true", help="write the result to docs/benchmarks.md")
    args = ap.parse_args()
    r = run(args.cycles, args.peer_rate_hz)
    print(HEADER)
    print(row(r))
    if r["jitter_p99_ms"] >= 1.0 or r["deadline_misses"]:
        print("target missed (p99 jitter < 1 ms, no deadline miss); on a busy host run the loop under SCHED_FIFO: "
              "chrt -f 10 python bench/loop_timing.py")
    if args.write:
        write_section(r)
        print("written to docs/benchmarks.md")


if __name__ == "__main__":
    main()
