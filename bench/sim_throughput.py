"""Simulator throughput: env-steps per second of sfdeploy's simulator beside learning-to-fly (l2f).

For each batch size, sfdeploy's ``Simulator.step`` (eager, and with ``compile=True``) and l2f's
``vectorN.step`` (N = the batch, where l2f ships that module: 1 ... 8192) are timed in the same
run in rounds: one window of each contender after the other. Every window records the CPU time
other processes took meanwhile (benchdoc.OtherLoad); an entry is the round in which they took the
least (all contenders of a row from the same round, so the ratios compare like with like), and a
row is marked busy when even that round had other processes taking more than benchdoc.BUSY_CORES.
One step is one 10 ms control period on both sides: sfdeploy runs the Crazyflie rate PID + mixer,
first-order motors and one semi-implicit Euler step (physics_substeps=1, 100 Hz rate loop, the
SimpleFlight setting) with ground contact; l2f integrates its multirotor model (motor speeds in the
state) with one RK4 step and shifts its action history. The second table is at equal physics work:
sfdeploy with physics_substeps=4 (four evaluations of the dynamics per step, as RK4 makes).

    python bench/sim_throughput.py [--threads 1] [--batches 1,1024,4096,16384] [--repeats 15] [--no-compile] [--write]
        [--section "## Simulator throughput, busy machine"]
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

from benchdoc import BUSY_CORES, OtherLoad, machine_line, write_section  # noqa: E402

SECTION = "## Simulator throughput"


class Ours:
    """sfdeploy's simulator holding a hover."""

    def __init__(self, vehicle, batch: int, compile: bool, physics_substeps: int = 1):
        from sfdeploy.sim import Simulator

        self.sim = Simulator(vehicle, batch, compile=compile, physics_substeps=physics_substeps)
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


def measure(contenders: dict, repeats: int, window_s: float) -> tuple[dict[str, float], float]:
    """Seconds per step of each contender in the least disturbed of ``repeats`` rounds (one window of each
    contender per round), and the cores other processes took in that round (the most of its windows)."""
    n = {}
    for name, c in contenders.items():
        c.step()
        t0 = time.perf_counter()
        c.step()
        n[name] = max(3, int(window_s / max(time.perf_counter() - t0, 1e-7)))
    best: tuple[float, dict[str, float]] = (float("inf"), {})
    for _ in range(repeats):
        times, others = {}, 0.0
        for name, c in contenders.items():
            c.refresh()
            with OtherLoad() as load:
                t0 = time.perf_counter()
                for _ in range(n[name]):
                    c.step()
                times[name] = (time.perf_counter() - t0) / n[name]
            others = max(others, load.cores)
        if others < best[0] or not best[1]:
            best = (others, times)
    return best[1], best[0]


def fmt_rate(batch: int, s: float | None) -> str:
    return "n/a" if s is None else f"{batch / s / 1e6:.2f} M/s ({s * 1e6:.0f} us)"


def fmt_ratio(ref_s: float | None, ours_s: float | None) -> str:
    """Throughput of ours over l2f's at the same batch (the inverse ratio of their step times)."""
    return "n/a" if ref_s is None or ours_s is None else f"{ref_s / ours_s:.2f}x"


def _row(batch: int, best: dict[str, float], others: float, ours: tuple[str, str]) -> tuple:
    eager, compiled, ref = best[ours[0]], best.get(ours[1]), best.get("l2f")
    return (batch, fmt_rate(batch, eager), fmt_rate(batch, compiled), fmt_rate(batch, ref), fmt_ratio(ref, eager),
            fmt_ratio(ref, compiled), f"{others:.2f}" + (" busy" if others > BUSY_CORES else ""))


def _print_row(row: tuple) -> None:
    print(f"{row[0]:>6}  {row[1]:>22}  {row[2]:>22}  {row[3]:>22}  {row[4]:>9}  {row[5]:>12}  {row[6]:>10}", flush=True)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--threads", type=int, default=1, help="torch and OpenMP threads (default 1)")
    ap.add_argument("--batches", default="1,1024,4096,16384")
    ap.add_argument("--equal-work-batches", default="1024,4096",
                    help="batches of the equal-physics-work table (sfdeploy at 4 substeps beside l2f's RK4)")
    ap.add_argument("--repeats", type=int, default=15, help="rounds per row; the least disturbed counts")
    ap.add_argument("--window", type=float, default=0.1, help="seconds per timed window")
    ap.add_argument("--no-compile", action="store_true", help="leave out compile=True")
    ap.add_argument("--write", action="store_true", help="write the table into docs/benchmarks.md")
    ap.add_argument("--section", default=SECTION, help=f"the section of docs/benchmarks.md to write (default {SECTION!r})")
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    from sfdeploy.paths import DEFAULT_VEHICLE
    from sfdeploy.vehicle import load_vehicle

    vehicle = load_vehicle(DEFAULT_VEHICLE)
    header = machine_line(args.threads)
    rows, equal_rows, compile_s = [], [], {}
    print(header)
    print(f"{'batch':>6}  {'sfdeploy eager':>22}  {'sfdeploy compiled':>22}  {'l2f':>22}  {'eager/l2f':>9}  "
          f"{'compiled/l2f':>12}  {'others':>10}")
    tables = ((rows, [int(b) for b in args.batches.split(",")], 1),
              (equal_rows, [int(b) for b in args.equal_work_batches.split(",") if b], 4))
    for out, batches, substeps in tables:
        if substeps != 1 and batches:
            print(f"equal physics work: sfdeploy at physics_substeps={substeps}")
        for batch in batches:
            contenders = {"eager": Ours(vehicle, batch, compile=False, physics_substeps=substeps)}
            if not args.no_compile:
                contenders["compiled"] = Ours(vehicle, batch, compile=True, physics_substeps=substeps)
                if substeps == 1:
                    compile_s[batch] = contenders["compiled"].first_step_s
            module = l2f_module(batch)
            if module is not None:
                contenders["l2f"] = L2f(module)
            best, others = measure(contenders, args.repeats, args.window)
            out.append(_row(batch, best, others, ("eager", "compiled")))
            _print_row(out[-1])
    if compile_s:
        print("compile=True first step (trace + inductor):", ", ".join(f"batch {b}: {s:.0f} s" for b, s in compile_s.items()))
    if args.write:
        head = ["| batch | sfdeploy eager | sfdeploy compiled | l2f | eager / l2f | compiled / l2f | others (cores) |",
                "|---:|---:|---:|---:|---:|---:|---:|"]
        table = head + ["| " + " | ".join(str(c) for c in r) + " |" for r in rows]
        equal = head + ["| " + " | ".join(str(c) for c in r) + " |" for r in equal_rows]
        compile_note = ("" if not compile_s else "First `compile=True` step (tracing + inductor, once per "
                        "simulator): " + ", ".join(f"batch {b} {s:.0f} s" for b, s in compile_s.items()) + ". ")
        l2f_note = "" if l2f_module(1024) is not None else (
            " l2f is not installed here (`pip install l2f` builds it from source; it had not finished after an hour "
            "on the busy machine): its columns are n/a.")
        body = "\n".join([
            args.section, "",
            f"`python bench/sim_throughput.py --write`: {header}. Env-steps per second (and time per "
            f"`step`) of one 10 ms control period. Each row is timed in {args.repeats} rounds of one window of about "
            f"{args.window:g} s per contender; the row shows the round during which other processes took the least "
            f"CPU ('others', in cores, the most of the round's windows; 'busy' above {BUSY_CORES:g}: then all its "
            "numbers are lower than on a quiet machine, the ratios less so since the contenders shared the round)."
            + l2f_note,
            "",
            *table, "",
            "At equal physics work: sfdeploy with `physics_substeps=4` (its dynamics evaluated four times per 10 ms "
            "step, as l2f's RK4 evaluates its own), the same rounds:", "",
            *equal, "",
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
        print("wrote", write_section(args.section, body))


if __name__ == "__main__":
    main()
