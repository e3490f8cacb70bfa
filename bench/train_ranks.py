"""Data-parallel training throughput: frames/s of ``sfdeploy train`` on 1 rank and on 2 gloo ranks (torchrun).

Run by hand:  python bench/train_ranks.py [--envs 1024] [--width 64] [--iterations 12] [--write]
Each row is a real training run (``sfdeploy train --nproc N``, num_envs split between the ranks); frames/s
is frames over the summed iteration wall time of rank 0 (rollout + update, which includes waiting for the
other rank at every all-reduce), the first two iterations left out (warm-up). Start-up (imports, process
group) is reported separately. The load average is sampled every second while the run lasts.
``--write`` puts the table into the ``## Data-parallel training`` section of docs/benchmarks.md.
"""

from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

from benchdoc import DOC, machine_line, write_section
from sfdeploy.train.runner import METRICS_NAME, read_metrics

SECTION = "## Data-parallel training"
WARMUP = 2


def run(nproc: int, threads: int, envs: int, width: int, steps: int, iterations: int) -> dict:
    """One training run; frames/s after warm-up, start-up time and the load average while it ran."""
    out = Path(tempfile.mkdtemp(prefix=f"sfdeploy_ranks{nproc}_")) / "run"
    sets = [f"num_envs={envs}", f"rollout_steps={steps}", f"actor_hidden=[{width},{width},{width}]",
            f"critic_hidden=[{width},{width},{width}]", f"threads={threads}", "eval_every=0", "final_eval=false",
            f"total_frames={envs * steps * iterations}", f"checkpoint_every={iterations}"]
    cmd = [sys.executable, "-m", "sfdeploy.cli.main", "train", "-o", str(out), "--nproc", str(nproc),
           *sum((["--set", s] for s in sets), [])]
    loads: list[float] = []
    stop = threading.Event()

    def sample() -> None:
        while not stop.wait(1.0):
            loads.append(os.getloadavg()[0])

    sampler = threading.Thread(target=sample, daemon=True)
    t0 = time.perf_counter()
    sampler.start()
    subprocess.run(cmd, check=True, stdout=subprocess.DEVNULL, env={**os.environ, "OMP_NUM_THREADS": str(threads)})
    total = time.perf_counter() - t0
    stop.set()
    rows = read_metrics(out / METRICS_NAME, iterations)[WARMUP:]
    seconds = sum(r["rollout_s"] + r["update_s"] for r in rows)
    frames = envs * steps * len(rows)
    return {"fps": frames / seconds, "iteration_s": seconds / len(rows),
            "startup_s": total - rows[-1]["wall_time_s"],
            "load": statistics.mean(loads) if loads else os.getloadavg()[0], "load_max": max(loads, default=0.0)}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--envs", type=int, default=1024, help="num_envs of the run (split between the ranks)")
    ap.add_argument("--width", type=int, default=64, help="hidden width of the 3-layer networks")
    ap.add_argument("--steps", type=int, default=32, help="rollout steps per iteration")
    ap.add_argument("--iterations", type=int, default=12)
    ap.add_argument("--write", action="store_true", help="write the table to docs/benchmarks.md")
    args = ap.parse_args()
    configs = ((1, 1), (1, 2), (2, 1))  # (ranks, torch threads per rank)
    lines = [SECTION, "",
             f"`python bench/train_ranks.py --envs {args.envs} --width {args.width} --iterations {args.iterations}`: "
             f"{machine_line(1)}. Each row is a real `sfdeploy train --nproc N` run of {args.envs} environments "
             f"in total (split between the ranks) x {args.steps} steps, {args.width}x3 networks, PPO 4 x 16 "
             f"minibatches; frames/s over the iterations after the first {WARMUP} (rank 0's wall time, which "
             "includes waiting for the other rank at each all-reduce); start-up is the rest of the command's "
             "wall time (imports, process group, checkpoint). The load average is the machine's, sampled every "
             "second during the run: other jobs were using the same two cores.", "",
             "| ranks | threads per rank | frames/s | s per iteration | start-up s | load avg (mean / max) |",
             "|---|---|---|---|---|---|"]
    for line in lines:
        print(line, flush=True)
    for nproc, threads in configs:
        r = run(nproc, threads, args.envs, args.width, args.steps, args.iterations)
        lines.append(f"| {nproc} | {threads} | {r['fps']:,.0f} | {r['iteration_s']:.2f} | {r['startup_s']:.1f} | "
                     f"{r['load']:.1f} / {r['load_max']:.1f} |")
        print(lines[-1], flush=True)
    lines += ["", "No GPU rows: there is no GPU on this machine (`--device cuda` with nccl is untested here)."]
    if args.write:
        write_section(SECTION, "\n".join(lines))
        print(f"written to {DOC}")


if __name__ == "__main__":
    main()
