"""Fine-tuning curve: figure-eight normal MED (x-y, 3-D, mean altitude error) against training minutes.

A fine-tuning run (``sfdeploy train --init``) keeps only its newest checkpoint; a copy of ``checkpoint.pt``
taken during the run into ``SNAPSHOTS/<n>/`` (n = rows of metrics.csv then) is one point of the curve.
Each snapshot and the starting policy (retargeted to the vehicle, minute 0) fly the figure-eight normal
case of ``sfdeploy eval`` on the vehicle (its effects on); the minutes are the run's training wall time
at that iteration (metrics.csv). Writes the section "Fine-tuning curve" of docs/benchmarks.md.

    python bench/finetune_curve.py RUN_DIR SNAPSHOTS VEHICLE.yaml [--start POLICY] [--note TEXT]
"""

from __future__ import annotations

import argparse
import csv
from pathlib import Path

import torch
from benchdoc import machine_line, write_section

from sfdeploy.control import PolicyController
from sfdeploy.errors import InputError
from sfdeploy.evaluate import BENCHMARK, evaluate
from sfdeploy.paths import DEFAULT_POLICY, display
from sfdeploy.policy import LoadedPolicy, load_policy
from sfdeploy.policy.retarget import deploy_metadata
from sfdeploy.vehicle import load_vehicle

FIG8 = BENCHMARK[1]


def fig8(policy: LoadedPolicy, vehicle) -> tuple[float, float, float]:
    """(x-y MED, 3-D MED, z mean) in m of the figure-eight normal case on ``vehicle``, retargeted as fly does."""
    meta, _ = deploy_metadata(policy.metadata, vehicle)
    s = evaluate(PolicyController(LoadedPolicy(policy.module, meta, policy.path)), vehicle, (FIG8,))[0].summary
    return s.mean, s.med_3d, s.z_mean


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("run")
    ap.add_argument("snapshots")
    ap.add_argument("vehicle")
    ap.add_argument("--start", default=str(DEFAULT_POLICY))
    ap.add_argument("--note", default="")
    args = ap.parse_args()
    torch.set_num_threads(1)
    vehicle = load_vehicle(args.vehicle)
    with open(Path(args.run) / "metrics.csv", newline="") as f:
        minutes = [float(r["wall_time_s"]) / 60 for r in csv.DictReader(f)]
    rows = [(0, 0.0, *fig8(load_policy(args.start), vehicle))]
    for d in sorted(Path(args.snapshots).iterdir(), key=lambda p: int(p.name)):
        try:
            policy = load_policy(d / "checkpoint.pt")
        except InputError:  # copied while the trainer was writing it
            continue
        it = int(policy.metadata.provenance["iterations"])
        rows.append((it, minutes[it - 1], *fig8(policy, vehicle)))
    final = load_policy(args.run)
    it = int(final.metadata.provenance["iterations"])
    rows = [r for r in rows if r[0] != it] + [(it, minutes[it - 1], *fig8(final, vehicle))]
    lines = ["## Fine-tuning curve", "", machine_line(1) + ".", "",
             f"`{final.metadata.provenance['command']}`", "",
             f"Figure-eight normal on `{vehicle.name}` (its effects on), laps 2-5, m; iteration 0 is "
             f"`{display(args.start)}` retargeted to the vehicle (what `fly` flies without fine-tuning). "
             + args.note, "",
             "| iteration | training minutes | MED x-y | MED 3-D | z mean |", "|---|---|---|---|---|"]
    lines += [f"| {i} | {m:.1f} | {xy:.4f} | {d3:.4f} | {z:+.4f} |" for i, m, xy, d3, z in rows]
    print(write_section("## Fine-tuning curve", "\n".join(lines) + "\n"))
    for r in rows:
        print(r)


if __name__ == "__main__":
    main()
