"""Training throughput: frames/s of the rollout (simulator + observation + reward + actor sampling)
and of the PPO update (4 epochs x 16 minibatches), at 1024, 4096 and 8192 environments.

Run by hand:  python bench/train_throughput.py [--widths 256,64] [--envs 1024,4096,8192] [--threads 2] [--write]
              [--section "## Training throughput, 1 thread"]
Prints a markdown table (and where the rollout time goes); ``--write`` puts it into the
``## Training throughput`` section of docs/benchmarks.md.
"""

from __future__ import annotations

import argparse
import time

import torch

from benchdoc import BUSY_CORES, DOC, OtherLoad, machine_line, write_section
from sfdeploy.paths import DEFAULT_VEHICLE
from sfdeploy.train.config import load_config
from sfdeploy.train.runner import Trainer
from sfdeploy.vehicle import load_vehicle

SECTION = "## Training throughput"


def measure(n_envs: int, width: int, steps: int, repeats: int, threads: int) -> dict:
    """Rollout and update frames/s of the least disturbed of ``repeats`` iterations (the one during which other
    processes took the least CPU; ``others`` cores), and the rollout's parts in ms per step, on ``threads``
    torch threads (the training config's, which the Trainer sets)."""
    cfg = load_config(None, [f"num_envs={n_envs}", f"rollout_steps={steps}", f"actor_hidden=[{width},{width},{width}]",
                             f"critic_hidden=[{width},{width},{width}]", "eval_every=0", "final_eval=false",
                             f"threads={threads}"])
    tr = Trainer(load_vehicle(DEFAULT_VEHICLE), cfg, "/tmp/sfdeploy_bench_train")
    assert torch.get_num_threads() == threads, (torch.get_num_threads(), threads)
    frames = n_envs * steps
    best = (float("inf"), float("inf"), float("inf"))  # (others' cores, rollout s, update s)
    for _ in range(repeats):
        with OtherLoad() as load:
            t0 = time.perf_counter()
            batch, _ = tr.rollout()
            t1 = time.perf_counter()
            tr.ppo.update(batch)
            t2 = time.perf_counter()
        best = min(best, (load.cores, t1 - t0, t2 - t1))
    others, best_r, best_u = best
    env, parts = tr.env, {}
    with torch.no_grad():
        obs, _ = env.observations()
        u, _ = tr.ppo.sample(obs)
        a = torch.tanh(u)
        thrust = torch.full((n_envs,), env.vehicle.hover_command())
        rates = torch.zeros(n_envs, 3)
        for name, fn in (("simulator step", lambda: env.sim.step(thrust, rates)),
                         ("observation", env.observations), ("actor sample", lambda: tr.ppo.sample(obs)),
                         ("env step (sim + reward + resets)", lambda: env.step(a))):
            fn()
            t = time.perf_counter()
            for _ in range(10):
                fn()
            parts[name] = (time.perf_counter() - t) / 10 * 1e3
    return {"rollout": frames / best_r, "update": frames / best_u, "total": frames / (best_r + best_u), "parts": parts,
            "others": others}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--widths", default="256,64")
    ap.add_argument("--envs", default="1024,4096,8192")
    ap.add_argument("--steps", type=int, default=32, help="rollout steps per iteration")
    ap.add_argument("--repeats", type=int, default=2)
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--write", action="store_true", help="write the table to docs/benchmarks.md")
    ap.add_argument("--section", default=SECTION, help=f"the section of docs/benchmarks.md to write (default {SECTION!r})")
    args = ap.parse_args()
    torch.set_num_threads(args.threads)  # (each Trainer sets it again from its config)
    lines = [args.section, "",
             f"`python bench/train_throughput.py --threads {args.threads}`: {machine_line(torch.get_num_threads())}. "
             "One iteration = rollout "
             f"of {args.steps} steps of every env (simulator, observation, reward, resets, actor sampling) + PPO update "
             "(critic values, GAE, 4 epochs x 16 minibatches, actor and critic). Of "
             f"{args.repeats} iterations the one during which other processes took the least CPU counts; 'others' "
             f"is that CPU in cores (busy: over {BUSY_CORES:g}, the row is slower than on a quiet machine). The "
             "sim ... env step columns are ms per call at that batch size.", "",
             "| networks | envs | rollout frames/s | update frames/s | iteration frames/s | sim step ms | "
             "observation ms | actor sample ms | env step ms | others (cores) |",
             "|---|---|---|---|---|---|---|---|---|---|"]
    for line in lines:
        print(line, flush=True)
    for w in (int(x) for x in args.widths.split(",")):
        for n in (int(x) for x in args.envs.split(",")):
            r = measure(n, w, args.steps, args.repeats, args.threads)
            p = r["parts"]
            busy = " busy" if r["others"] > BUSY_CORES else ""
            lines.append(f"| {w}x3 | {n} | {r['rollout']:,.0f} | {r['update']:,.0f} | {r['total']:,.0f} | "
                         f"{p['simulator step']:.2f} | {p['observation']:.2f} | {p['actor sample']:.2f} | "
                         f"{p['env step (sim + reward + resets)']:.2f} | {r['others']:.2f}{busy} |")
            print(lines[-1], flush=True)
    if args.write:
        write_section(args.section, "\n".join(lines))
        print(f"written to {DOC}")


if __name__ == "__main__":
    main()
