"""Policy latency: TorchScript single-observation inference on one CPU thread, p50/p99 over many calls.

Loads a bundle (default: the released SimpleFlight policy) as ``fly`` does, with ``load_policy``
(the network rebuilt from ``checkpoint.pt`` and compiled to TorchScript: the graph of the bundle's
``policy.ts``, row "torch.jit.load") and times ``module(obs)`` for one (1, 42) observation under
``torch.inference_mode()``, as the flight loop calls it; also the frozen module
(``torch.jit.freeze``, what ``PolicyController`` runs) and ``torch.jit.optimize_for_inference``.
Each call is timed by the wall clock and by the thread's CPU clock (which does not count the time
the thread was preempted by other jobs); the run is repeated and the best run (lowest wall p99)
counts, since other jobs share the machine.

    python bench/policy_latency.py [--policy DIR] [--calls 20000] [--runs 5] [--write]
"""

from __future__ import annotations

import argparse
import time
import warnings

import numpy as np
import torch

from benchdoc import machine_line, write_section

SECTION = "## Policy latency"


def latencies(module, obs: torch.Tensor, calls: int) -> tuple[np.ndarray, np.ndarray]:
    """Per-call wall and thread-CPU times in us."""
    wall, cpu = np.empty(calls), np.empty(calls)
    with torch.inference_mode():
        for _ in range(500):  # the TorchScript profiling executor optimises the graph on the first calls
            module(obs)
        for i in range(calls):
            t0, c0 = time.perf_counter(), time.thread_time()
            module(obs)
            cpu[i], wall[i] = time.thread_time() - c0, time.perf_counter() - t0
    return wall * 1e6, cpu * 1e6


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--policy", default=None, help="bundle directory or checkpoint.pt (default: the released policy)")
    ap.add_argument("--calls", type=int, default=20000)
    ap.add_argument("--runs", type=int, default=5)
    ap.add_argument("--write", action="store_true", help="write the table into docs/benchmarks.md")
    args = ap.parse_args()
    torch.set_num_threads(1)
    from sfdeploy.paths import DEFAULT_POLICY
    from sfdeploy.policy import load_policy

    policy = load_policy(args.policy or DEFAULT_POLICY)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", DeprecationWarning)
        modules = {"torch.jit.load": policy.module, "+ torch.jit.freeze": torch.jit.freeze(policy.module.eval()),
                   "+ optimize_for_inference": torch.jit.optimize_for_inference(torch.jit.freeze(policy.module.eval()))}
    obs = torch.randn(1, policy.metadata.observation.dim, generator=torch.Generator().manual_seed(0))
    with torch.inference_mode():
        ref = policy.module(obs)
        diffs = {name: float((m(obs) - ref).abs().max()) for name, m in modules.items()}
    header = machine_line(1)
    print(header)
    rows = []
    for name, module in modules.items():
        best = None
        for _ in range(args.runs):
            wall, cpu = latencies(module, obs, args.calls)
            stats = [float(np.percentile(x, q)) for x in (wall, cpu) for q in (50, 99)]
            if best is None or stats[1] < best[1]:
                best = stats
        rows.append((name, *best, diffs[name]))
        print(f"{name:26s} wall p50 {best[0]:6.1f} us  p99 {best[1]:7.1f} us   cpu p50 {best[2]:6.1f} us  "
              f"p99 {best[3]:6.1f} us   max |action - plain| {diffs[name]:.1e}", flush=True)
    if args.write:
        table = ["| module | wall p50 | wall p99 | CPU p50 | CPU p99 | max abs action diff to plain |",
                 "|---|---:|---:|---:|---:|---:|"]
        table += [f"| {n} | {a:.0f} us | {b:.0f} us | {c:.0f} us | {d:.0f} us | {e:.1e} |" for n, a, b, c, d, e in rows]
        body = "\n".join([
            SECTION, "",
            f"`python bench/policy_latency.py --write`: {header}. Policy `{policy.path}`, one (1, "
            f"{policy.metadata.observation.dim}) observation per call under `torch.inference_mode()`, "
            f"{args.calls} calls per run after 500 warm-up calls, best of {args.runs} runs (lowest wall p99). "
            "Wall: `time.perf_counter`; CPU: `time.thread_time` (leaves out the time the thread was preempted, "
            "which is most of the wall p99 when other jobs share the 2 cores). Target: p99 < 200 us.", "",
            *table, "",
            "`PolicyController` runs the frozen module (`torch.jit.freeze` at construction: bit-identical "
            "actions). `optimize_for_inference` is a little faster again but changes actions by about 1e-6 "
            "(a different matmul path), so it is not used; the exported `policy.ts` is unchanged.",
        ])
        print("wrote", write_section(SECTION, body))


if __name__ == "__main__":
    main()
