"""Simulator throughput: env-steps per second of sfdeploy's simulator beside learning-to-fly (l2f).

For each batch size, sfdeploy's ``Simulator.step`` (eager, and with ``compile=True``) and l2f's
``vectorN.step`` (N = the batch, where l2f ships that module: 1 ... 8192) are timed in the same
run, interleaved window by window; each entry is the best of ``--repeats`` windows (the least
disturbed one: other jobs share the machine). One step is one 10 ms control period on both sides:
sfdeploy runs the Crazyflie rate PID + mixer, first-order motors and one semi-implicit Euler step
(physics_substeps=1, 100 Hz rate loop, the SimpleFlight setting) with ground contact; l2f integrates
its multirotor model (motor speeds in the state) with one RK4 step and shifts its action history.

    python bench/sim_throughput.py [--threads 1] [--batches 1,1024,4096,16384] [--repeats 15] [--no-compile] [--write]
"""

from __future__ import annotations

import argparse
import os
import sys
import time


def _threads() -> int:
    for i, arg in enumerate(sys.argv):
        if arg == "--threads" and i + 1 < len(sys.argv):
            return int(sys.argv[i + 1])
        if arg.startswith("--threads="):
            return int(arg.split("=", 1)[1])
    return 1


# l2f parallelises with OpenMP: its thread count is read when the runtime loads, so set it first
os.environ.setdefault("OMP_NUM_THREADS", str(_threads()))

import torch  # noqa: E402

from benchdoc import machine_line, write_section  # noqa: E402

SECTION = "## Simulator throughput"


class Ours:
    """sfdeploy's simulator holding a hover."""

    def __init__(self, vehicle, batch: int, compile: bool):
        from sfdeploy.sim import Simulator

        self.sim = Simulator(vehicle, batch, compile=compile)
        self.thrust = torch.full((batch,), vehicle.hover_command())
        self.rates = torch.zeros(batch, 3)
        t0 = time.perf_counter()
        self.step()
        self.first_step_s = time.perf_counter() - t0  # with compile=True: tracing + inductor

    def step(self) -> None:
        self.sim.step(self.thrust, self.rates)

    def refresh(self) -> None:
        """Nothing to do: a hover stays a hover."""


class L2f:
    """learning-to-fly's vectorised environment, stepped with zero actions; re-initialised between windows."""

    def __init__(self, module):
        import l2f
        import numpy as np

        self.vec = module
        self.device = l2f.Device()
        self.rng, self.env, self.params = module.VectorRng(), module.VectorEnvironment(), module.VectorParameters()
        self.state, self.next = module.VectorState(), module.VectorState()
        module.initialize_rng(self.device, self.rng, 0)
        module.initialize_environment(self.device, self.env)
        module.sample_initial_parameters(self.device, self.env, self.params, self.rng)
        self.action = np.zeros((self.env.N_ENVIRONMENTS, 4), dtype=np.float32)
        self.refresh()

    def step(self) -> None:
        self.vec.step(self.device, self.env, self.params, self.state, self.action, self.next, self.rng)
        self.state, self.next = self.next, self.state

    def refresh(self) -> None:
        self.vec.sample_initial_state(self.device, self.env, self.params, self.state, self.rng)


def l2f_module(batch: int):
    try:
        import l2f
    except ImportError:
        return None
    return getattr(l2f, f"vector{batch}", None)


def measure(contenders: dict, repeats: int, window_s: float) -> dict[str, float]:
    """Best seconds per step of each contender, windows interleaved across contenders."""
    n = {}
    for name, c in contenders.items():
        c.step()
        t0 = time.perf_counter()
        c.step()
        n[name] = max(3, int(window_s / max(time.perf_counter() - t0, 1e-7)))
    best = {name: float("inf") for name in contenders}
    for _ in range(repeats):
        for name, c in contenders.items():
            c.refresh()
            t0 = time.perf_counter()
            for _ in range(n[name]):
                c.step()
            best[name] = min(best[name], (time.perf_counter() - t0) / n[name])
    return best


def fmt_rate(batch: int, s: float | None) -> str:
    return "n/a" if s is None else f"{batch / s / 1e6:.2f} M/s ({s * 1e6:.0f} us)"


def fmt_ratio(ref_s: float | None, ours_s: float | None) -> str:
    """Throughput of ours over l2f's at the same batch (the inverse ratio of their step times)."""
    return "n/a" if ref_s is None or ours_s is None else f"{ref_s / ours_s:.2f}x"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--threads", type=int, default=1, help="torch and OpenMP threads (default 1)")
    ap.add_argument("--batches", default="1,1024,4096,16384")
    ap.add_argument("--repeats", type=int, default=15, help="timed windows per entry; the best counts")
    ap.add_argument("--window", type=float, default=0.1, help="seconds per timed window")
    ap.add_argument("--no-compile", action="store_true", help="leave out compile=True")
    ap.add_argument("--write", action="store_true", help="write the table into docs/benchmarks.md")
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    from sfdeploy.paths import DEFAULT_VEHICLE
    from sfdeploy.vehicle import load_vehicle

    vehicle = load_vehicle(DEFAULT_VEHICLE)
    header = machine_line(args.threads)
    rows, compile_s = [], {}
    print(header)
    print(f"{'batch':>6}  {'sfdeploy eager':>22}  {'sfdeploy compiled':>22}  {'l2f':>22}  {'eager/l2f':>9}  "
          f"{'compiled/l2f':>12}")
    for batch in (int(b) for b in args.batches.split(",")):
        contenders = {"eager": Ours(vehicle, batch, compile=False)}
        if not args.no_compile:
            contenders["compiled"] = Ours(vehicle, batch, compile=True)
            compile_s[batch] = contenders["compiled"].first_step_s
        module = l2f_module(batch)
        if module is not None:
            contenders["l2f"] = L2f(module)
        best = measure(contenders, args.repeats, args.window)
        eager, compiled, ref = best["eager"], best.get("compiled"), best.get("l2f")
        row = (batch, fmt_rate(batch, eager), fmt_rate(batch, compiled), fmt_rate(batch, ref), fmt_ratio(ref, eager),
               fmt_ratio(ref, compiled))
        rows.append(row)
        print(f"{row[0]:>6}  {row[1]:>22}  {row[2]:>22}  {row[3]:>22}  {row[4]:>9}  {row[5]:>12}", flush=True)
    if compile_s:
        print("compile=True first step (trace + inductor):", ", ".join(f"batch {b}: {s:.0f} s" for b, s in compile_s.items()))
    if args.write:
        table = ["| batch | sfdeploy eager | sfdeploy compiled | l2f | eager / l2f | compiled / l2f |",
                 "|---:|---:|---:|---:|---:|---:|"] + ["| " + " | ".join(str(c) for c in r) + " |" for r in rows]
        compile_note = ("" if not compile_s else "First `compile=True` step (tracing + inductor, once per "
                        "simulator): " + ", ".join(f"batch {b} {s:.0f} s" for b, s in compile_s.items()) + ". ")
        body = "\n".join([
            SECTION, "",
            f"`python bench/sim_throughput.py --write`: {header}. Env-steps per second (and time per "
            f"`step`) of one 10 ms control period, best of {args.repeats} interleaved windows of about "
            f"{args.window:g} s per entry (the best window is the least disturbed one when other jobs share the "
            "cores).", "",
            *table, "",
            "What a step is: sfdeploy runs the Crazyflie rate PID and mixer, first-order motors and one "
            "semi-implicit Euler step (100 Hz rate loop, `physics_substeps=1`, the SimpleFlight setting) with "
            "ground contact; l2f (`pip show l2f`, vectorN modules up to 8192) integrates its multirotor model "
            "(rotor speeds in the state, no onboard rate controller: the action is the motor command) with one "
            "RK4 step per 10 ms and shifts a 16-step action history. "
            + compile_note
            + "The compiled path traces the pure control period once (`make_fx`) and compiles it with inductor "
            "into one fused loop over the batch; no dynamo guards run per step. Targets (issue 2): compiled at "
            "4096 >= 1.0x l2f, eager at 4096 >= 0.5x l2f, a batch-1 step < 100 us.",
        ])
        print("wrote", write_section(SECTION, body))


if __name__ == "__main__":
    main()
