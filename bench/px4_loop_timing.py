"""PX4 loop timing: the 100 Hz flight loop over the MAVLink link against ``sfdeploy px4-sim`` in another process.

Starts ``sfdeploy px4-sim`` on a free loopback port, exports the released policy for the Air
(``--retarget``; or flies the geometric baseline), connects a ``Px4Link`` (heartbeat, ODOMETRY at
100 Hz, OFFBOARD, arm) and flies ``--cycles`` control periods (take-off, hover, figure-eight laps,
hover, landing). Reports the control period p50/p99/max and deadline misses, the time the loop spends
in the link's ``read_state()`` and ``send()`` (all the MAVLink handling the loop sees; the socket belongs
to the link's I/O thread) p50/p99/max, the age of the state when read, with the load average.
``--write`` puts the table in the ``## PX4 loop timing`` section of docs/benchmarks.md.

    python bench/px4_loop_timing.py [--cycles 3000] [--controller policy|baseline] [--rate-hz 400] [--write]
"""

from __future__ import annotations

import argparse
import datetime
import os
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import torch

ROOT = Path(__file__).resolve().parents[1]
HEADING = "## PX4 loop timing"


def _port() -> int:
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind(("127.0.0.1", 0))
    port = sock.getsockname()[1]
    sock.close()
    return port


def _timed(fn, out: list):
    def wrapper(*args):
        start = time.perf_counter()
        try:
            return fn(*args)
        finally:
            out.append(time.perf_counter() - start)
    return wrapper


def measure(cycles: int, controller_kind: str, rate_hz: float | None, stale_periods: int, compile: bool) -> dict:
    from sfdeploy.cli.main import main as cli
    from sfdeploy.control import GeometricController, PolicyController
    from sfdeploy.flight.loop import run_flight
    from sfdeploy.flight.safety import SafetyConfig, SafetyMonitor
    from sfdeploy.logs.flight_log import FlightLogWriter
    from sfdeploy.paths import CALIBRATION_DIR, DEFAULT_POLICY
    from sfdeploy.policy import load_policy
    from sfdeploy.px4.link import Px4Link
    from sfdeploy.trajectories import FlightPlan, make_trajectory
    from sfdeploy.vehicle import load_vehicle

    torch.set_num_threads(1)
    air = load_vehicle(CALIBRATION_DIR / "air.yaml")
    port = _port()
    sim_args = ["px4-sim", "--port", str(port), "--json"] + ([] if rate_hz is None else ["--rate-hz", f"{rate_hz:g}"])
    sim_args += ["--compile"] if compile else []
    sim = subprocess.Popen([sys.executable, "-m", "sfdeploy.cli.main", *sim_args], stdout=subprocess.PIPE,
                           stderr=subprocess.STDOUT, text=True)
    reads: list[float] = []
    sends: list[float] = []
    acts: list[float] = []
    ages: list[float] = []
    try:
        sim.stdout.readline()  # "px4-sim up" (after compiling, with --compile)
        with tempfile.TemporaryDirectory() as tmp:
            if controller_kind == "baseline":
                controller = GeometricController(air)
            else:
                bundle = Path(tmp) / "air_bundle"
                cli(["export", str(DEFAULT_POLICY), "--platform", "air", "--retarget", "-o", str(bundle), "--json"])
                controller = PolicyController(load_policy(bundle))
            period = controller.control_period
            link = Px4Link(f"udpin:127.0.0.1:{port}", air)
            start = time.perf_counter()
            link.connect()
            connect_s = time.perf_counter() - start
            read = link.read_state

            def read_and_age():
                sample = read()
                ages.append(time.time() - sample.t_host)
                return sample

            link.read_state = _timed(read_and_age, reads)
            link.send = _timed(link.send, sends)
            controller.act = _timed(controller.act, acts)
            track = make_trajectory("figure8", "normal", laps=max(0.2, (cycles * period - 8.0) / 5.5))
            plan = FlightPlan(track, origin=read().state.p[0], takeoff_time=2.5, hover_time=1.5, land_time=2.5)
            writer = FlightLogWriter(Path(tmp) / "flight.csv", extra_columns=link.extra_columns)
            load_before = os.getloadavg()[0]
            result = run_flight(link, controller, plan, writer,
                                SafetyMonitor(SafetyConfig(stale_periods=stale_periods), period), period, connect=False)
            load_after = os.getloadavg()[0]
    finally:
        sim.terminate()
        sim.wait(10)
    ms = lambda xs: np.asarray(xs) * 1e3  # noqa: E731
    per, r, s, c, a = ms(result.stats.periods), ms(reads), ms(sends), ms(acts), ms(ages)
    q = lambda x: (float(np.percentile(x, 50)), float(np.percentile(x, 99)), float(x.max()))  # noqa: E731
    return {"cycles": result.steps, "completed": result.completed, "reason": result.reason, "connect_s": connect_s,
            "controller": controller.name, "rate_hz": rate_hz or air.rate_controller.rate_hz, "compiled": compile,
            "period": q(per), "deadline_misses": result.stats.deadline_misses, "read": q(r), "send": q(s), "act": q(c),
            "age": q(a), "load": (load_before + load_after) / 2}


def render(r: dict, argv: str) -> str:
    fmt = lambda t: " | ".join(f"{x:.3f}" for x in t)  # noqa: E731
    return "\n".join([
        HEADING, "",
        f"`python bench/px4_loop_timing.py {argv}`: the 100 Hz flight loop ({r['controller']}; take-off, figure-eight, "
        f"landing) over `Px4Link` (pymavlink, UDP loopback) against `sfdeploy px4-sim` in another process (PX4 rate "
        f"loop at {r['rate_hz']:g} Hz{', simulator compiled' if r['compiled'] else ''}); 2-core AMD EPYC VM, torch {torch.__version__} CPU, "
        f"{datetime.date.today().isoformat()}; load average {r['load']:.1f} while it ran (other work on the machine); "
        f"connect (heartbeat, streams, > 1 s of setpoints, OFFBOARD, arm) {r['connect_s']:.2f} s. read/send: time spent in "
        "`read_state()` / `send()`, i.e. all the MAVLink handling the loop sees (the socket is the I/O thread's); "
        "state age: host time since the ODOMETRY sample arrived; the controller's act() (pure computation) shows "
        "how much of a tail the machine itself adds.", "",
        "| | p50 (ms) | p99 (ms) | max (ms) |", "|---|---|---|---|",
        f"| control period ({r['cycles']} cycles, {r['deadline_misses']} deadline misses) | {fmt(r['period'])} |",
        f"| read_state() | {fmt(r['read'])} |", f"| send() | {fmt(r['send'])} |",
        f"| controller act() | {fmt(r['act'])} |", f"| state age at read | {fmt(r['age'])} |", "",
        f"Flight: {'completed' if r['completed'] else 'stopped: ' + r['reason']}.", ""])


def write_docs(text: str) -> None:
    path = ROOT / "docs" / "benchmarks.md"
    lines = path.read_text().splitlines() if path.exists() else ["# Benchmarks", ""]
    if HEADING in lines:
        begin = lines.index(HEADING)
        end = next((i for i in range(begin + 1, len(lines)) if lines[i].startswith("## ")), len(lines))
        lines[begin:end] = text.splitlines()
    else:
        lines += [""] + text.splitlines()
    path.write_text("\n".join(lines).rstrip("\n") + "\n")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cycles", type=int, default=3000)
    ap.add_argument("--controller", choices=("policy", "baseline"), default="policy")
    ap.add_argument("--rate-hz", type=float, default=None, help="px4-sim's rate loop (default: the Air's 400 Hz)")
    ap.add_argument("--stale-periods", type=int, default=3, help="the safety monitor's stale-state limit")
    ap.add_argument("--compile", action="store_true", help="px4-sim --compile (minutes to start, then cheap steps)")
    ap.add_argument("--write", action="store_true", help="write the result to docs/benchmarks.md")
    args = ap.parse_args()
    r = measure(args.cycles, args.controller, args.rate_hz, args.stale_periods, args.compile)
    text = render(r, " ".join(sys.argv[1:]).replace("--write", "").strip())
    print(text)
    if args.write:
        write_docs(text)
        print("written to docs/benchmarks.md")


if __name__ == "__main__":
    main()
