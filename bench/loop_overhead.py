"""Flight-loop overhead: the 100 Hz loop's own work per period at a batch of one, without the link I/O.

Flies the released policy over the in-process simulator link (take-off, hover, the normal
figure-eight, hover, landing; the loop runs as fast as it can) and times each period from one
``on_tick`` to the next, minus the time spent in the link's ``read_state`` and ``send`` (the
simulator step and its state read-out). What is left is the loop's own work: safety checks,
observation, policy, command check, log row and file write. Wall clock and the thread's CPU clock
(which leaves out preemption by other jobs); best of ``--runs`` flights (lowest wall p99).
``--baseline DIR`` runs the same measurement on another checkout (e.g. the commit before a change)
in a subprocess, for a before/after table.

    python bench/loop_overhead.py [--laps 2] [--runs 3] [--baseline DIR] [--write]
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

SECTION = "## Flight loop overhead"


def fly_once(laps: float) -> dict[str, float]:
    import torch

    from sfdeploy.control import PolicyController
    from sfdeploy.flight.loop import run_flight
    from sfdeploy.flight.safety import SafetyConfig, SafetyMonitor
    from sfdeploy.links.sim_link import SimLink
    from sfdeploy.logs.flight_log import FlightLogWriter
    from sfdeploy.paths import DEFAULT_POLICY, DEFAULT_VEHICLE
    from sfdeploy.policy import load_policy
    from sfdeploy.trajectories import FlightPlan, make_trajectory
    from sfdeploy.vehicle import load_vehicle

    torch.set_num_threads(1)
    vehicle = load_vehicle(DEFAULT_VEHICLE)
    controller = PolicyController(load_policy(DEFAULT_POLICY))
    io_wall, io_cpu = [], []

    class TimedLink(SimLink):
        """The simulator link, with the time of its I/O (read_state + send) recorded per period."""

        def read_state(self):
            t0, c0 = time.perf_counter(), time.thread_time()
            sample = super().read_state()
            io_wall.append(time.perf_counter() - t0)
            io_cpu.append(time.thread_time() - c0)
            return sample

        def send(self, cmd) -> None:
            t0, c0 = time.perf_counter(), time.thread_time()
            super().send(cmd)
            io_wall[-1] += time.perf_counter() - t0
            io_cpu[-1] += time.thread_time() - c0

    link = TimedLink(vehicle, on_ground=True)
    link.connect()
    origin = link.read_state().state.p[0]
    plan = FlightPlan(make_trajectory("figure8", "normal", laps=laps), origin=origin, takeoff_time=2.5,
                      hover_time=1.5, land_time=2.5)
    ticks_wall, ticks_cpu = [], []

    def on_tick(*_) -> None:
        ticks_wall.append(time.perf_counter())
        ticks_cpu.append(time.thread_time())

    with tempfile.TemporaryDirectory() as tmp:
        writer = FlightLogWriter(Path(tmp) / "flight.csv", extra_columns=link.extra_columns)
        t0 = time.perf_counter()
        result = run_flight(link, controller, plan, writer, SafetyMonitor(SafetyConfig(), 0.01), 0.01,
                            on_tick=on_tick, connect=False)
        total = time.perf_counter() - t0
    # period k runs from tick k-1 to tick k; its I/O is entry k of io (entry 0 is the read before the flight)
    own_wall = (np.diff(ticks_wall) - np.asarray(io_wall[2:len(ticks_wall) + 1])) * 1e3
    own_cpu = (np.diff(ticks_cpu) - np.asarray(io_cpu[2:len(ticks_cpu) + 1])) * 1e3
    io = np.asarray(io_wall[2:]) * 1e3
    return {"periods": result.steps, "completed": result.completed, "flight_s": total,
            "own_p50": float(np.percentile(own_wall, 50)), "own_p99": float(np.percentile(own_wall, 99)),
            "own_max": float(own_wall.max()), "cpu_p50": float(np.percentile(own_cpu, 50)),
            "cpu_p99": float(np.percentile(own_cpu, 99)), "io_p50": float(np.percentile(io, 50))}


def best_of(runs: int, laps: float) -> dict[str, float]:
    results = [fly_once(laps) for _ in range(runs)]
    return min(results, key=lambda r: r["own_p99"])


def baseline(path: str, runs: int, laps: float) -> dict[str, float]:
    """The same measurement with ``path`` first on PYTHONPATH (another checkout's sfdeploy)."""
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(Path(path).resolve()), os.environ.get("PYTHONPATH", "")])}
    code = (f"import json, sys; sys.path.insert(0, {str(Path(__file__).parent)!r}); import loop_overhead as b; "
            f"print(json.dumps(b.best_of({runs}, {laps})))")
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, check=True,
                         cwd=str(Path(path).resolve()))
    return json.loads(out.stdout.strip().splitlines()[-1])


def line(name: str, r: dict[str, float]) -> str:
    return (f"| {name} | {r['periods']} | {r['own_p50']:.2f} ms | {r['own_p99']:.2f} ms | {r['own_max']:.1f} ms | "
            f"{r['cpu_p50']:.2f} ms | {r['cpu_p99']:.2f} ms | {r['io_p50']:.2f} ms | {r['flight_s']:.1f} s |")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--laps", type=float, default=2.0)
    ap.add_argument("--runs", type=int, default=3)
    ap.add_argument("--baseline", default=None, help="another checkout to measure the same way (before/after)")
    ap.add_argument("--write", action="store_true", help="write the table into docs/benchmarks.md")
    args = ap.parse_args()
    from benchdoc import machine_line, write_section

    header = machine_line(1)
    rows = []
    if args.baseline:
        rows.append(("baseline " + Path(args.baseline).name, baseline(args.baseline, args.runs, args.laps)))
    rows.append(("this checkout", best_of(args.runs, args.laps)))
    table = ["| code | periods | own work p50 | p99 | max | CPU p50 | CPU p99 | link I/O p50 | whole flight |",
             "|---|---:|---:|---:|---:|---:|---:|---:|---:|"] + [line(n, r) for n, r in rows]
    print(header)
    print("\n".join(table))
    if args.write:
        body = "\n".join([
            SECTION, "",
            f"`python bench/loop_overhead.py --write`: {header}. The released policy flies take-off, hover, "
            f"{args.laps:g} laps of the normal figure-eight, hover and landing over the in-process simulator link "
            "(not paced: the loop runs as fast as it can). Own work = time from one period's end to the next minus "
            "the link's `read_state` + `send` (the simulator step and its state read-out). Wall clock and thread CPU "
            f"clock; best of {args.runs} flights (lowest wall p99: other jobs shared the 2 cores). Target: own "
            "work p99 < 2 ms.", "",
            *table,
        ])
        print("wrote", write_section(SECTION, body))


if __name__ == "__main__":
    main()
