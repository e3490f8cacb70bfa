"""Simulator throughput of two checkouts, before and after a refactor, measured in alternating rounds.

Each round times ``Simulator.step`` (hover command, the SimpleFlight Crazyflie) of the checkout "before"
and then of "after", each in a fresh process with that checkout first on ``PYTHONPATH``, for every batch
size and for eager and ``compile=True``; the window's CPU taken by other processes is recorded
(benchdoc.OtherLoad). An entry is the median over rounds of steps/s; the ratio after/before is of
windows taken in the same round, so a busy machine slows both sides alike.

    python bench/physics_core_throughput.py --before /work/wt/before --after . [--rounds 5] [--write]
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
from pathlib import Path

from benchdoc import BUSY_CORES, machine_line, write_section

SECTION = "## Physics core redesign: throughput before and after"
_WINDOW = r"""
import json, sys, time, torch
sys.path.insert(0, {bench!r})
from benchdoc import OtherLoad
from sfdeploy.paths import DEFAULT_VEHICLE
from sfdeploy.sim import Simulator
from sfdeploy.vehicle import load_vehicle
torch.set_num_threads(1)
vehicle = load_vehicle(DEFAULT_VEHICLE)
out = {{}}
for batch in {batches!r}:
    for compile in (False, True):
        sim = Simulator(vehicle, batch, compile=compile)
        thrust, rates = torch.full((batch,), vehicle.hover_command()), torch.zeros(batch, 3)
        for _ in range(20):
            sim.step(thrust, rates)
        n, t0 = 0, time.perf_counter()
        with OtherLoad() as load:
            while time.perf_counter() - t0 < {window!r}:
                sim.step(thrust, rates)
                n += 1
        out[f"{{batch}} {{'compile' if compile else 'eager'}}"] = (n * batch / (time.perf_counter() - t0), load.cores)
print(json.dumps(out))
"""


def _window(checkout: Path, batches: list[int], window: float) -> dict:
    code = _WINDOW.format(bench=str(Path(__file__).resolve().parent), batches=batches, window=window)
    env = {**os.environ, "PYTHONPATH": str(checkout), "OMP_NUM_THREADS": "1"}
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, check=True,
                         cwd=checkout)
    return json.loads(out.stdout.strip().splitlines()[-1])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--before", required=True, type=Path)
    ap.add_argument("--after", default=Path("."), type=Path)
    ap.add_argument("--batches", default="1,1024,4096")
    ap.add_argument("--rounds", type=int, default=5)
    ap.add_argument("--window", type=float, default=1.0, help="seconds per timed window")
    ap.add_argument("--write", action="store_true", help="write the section of docs/benchmarks.md")
    args = ap.parse_args()
    batches = [int(b) for b in args.batches.split(",")]
    started = machine_line(threads=1)
    rounds = []
    for r in range(args.rounds):
        rounds.append({side: _window(path.resolve(), batches, args.window)
                       for side, path in (("before", args.before), ("after", args.after))})
        print(f"round {r + 1}/{args.rounds} done", file=sys.stderr)
    rows = ["| batch | mode | before, steps/s | after, steps/s | after / before (median of rounds) | other CPU, cores |",
            "|---|---|---|---|---|---|"]
    for key in rounds[0]["before"]:
        before = statistics.median(x["before"][key][0] for x in rounds)
        after = statistics.median(x["after"][key][0] for x in rounds)
        ratio = statistics.median(x["after"][key][0] / x["before"][key][0] for x in rounds)
        other = statistics.median(max(x["before"][key][1], x["after"][key][1]) for x in rounds)
        busy = " (busy)" if other > BUSY_CORES else ""
        batch, mode = key.split()
        rows.append(f"| {batch} | {mode} | {before:,.0f} | {after:,.0f} | {ratio:.2f} | {other:.2f}{busy} |")
    table = "\n".join(rows)
    print(table)
    if args.write:
        write_section(SECTION, "\n".join([
            SECTION, "", f"`python bench/physics_core_throughput.py --before {args.before} --after {args.after} "
            f"--rounds {args.rounds} --write`: {started}. One thread, {args.window:g} s windows, env-steps per "
            "second of `Simulator.step` holding a hover.", "", table]))


if __name__ == "__main__":
    main()
