"""``sfdeploy train``: PPO with the SimpleFlight recipe on the bundled simulator, for any vehicle model."""

from __future__ import annotations

import argparse
import math
import shlex
import time
from pathlib import Path

from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn
from rich.table import Table

from ..errors import InputError
from ..paths import display, resolve
from ..units import seconds_to_minutes
from .common import add_vehicle_arg, check_device, console, print_json, vehicle_from_args


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("train", help="train a SimpleFlight policy for a vehicle model (PPO, batched simulator)",
                       description="PPO with the SimpleFlight recipe (asymmetric actor-critic, polynomial/zigzag "
                                   "references, smoothness reward) on the batched simulator. Writes a policy bundle, "
                                   "metrics.csv, training_curve.png and README.md into the output directory; "
                                   "ends with the eval table of the new policy.")
    add_vehicle_arg(p, "the vehicle model to train for")
    p.add_argument("-o", "--output", required=True, help="output directory, e.g. policies/my_policy")
    p.add_argument("--config", default=None, help="YAML config (keys of sfdeploy.train.config.TrainConfig)")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help="override a config value, e.g. --set num_envs=4096 --set ppo.lr=3e-4 --set dr.k_f=[0.7,1.3]")
    p.add_argument("--device", default="cpu", help="torch device (cpu, cuda)")
    p.add_argument("--nproc", type=int, default=1, metavar="N",
                   help="data-parallel ranks on this machine (torchrun; num_envs is split between them; "
                        "gloo on CPU, one GPU per rank with --device cuda)")
    p.add_argument("--init", default=None, metavar="POLICY_DIR",
                   help="fine-tune: start from this bundle's actor (thrust retargeted to --vehicle; without a critic "
                        "in it the critic first learns with the actor frozen, config init_critic_iterations)")
    p.add_argument("--resume", action="store_true", help="continue the run in --output from its checkpoint")
    p.add_argument("--seed", type=int, default=None, help="seed (overrides the config's)")
    p.add_argument("--json", action="store_true", help="print the final results as JSON")
    p.set_defaults(func=run)


def command_line(args: argparse.Namespace, nproc: int = 1) -> str:
    """This command as it reproduces the run on ``nproc`` ranks (a resumed run's history is kept by the trainer)."""
    parts = ["sfdeploy", "train", *train_arguments(args, display(resolve(args.vehicle)))]
    if nproc > 1:
        parts += ["--nproc", str(nproc)]
    return shlex.join(parts)


def train_arguments(args: argparse.Namespace, vehicle: str) -> list[str]:
    """The arguments of this command but ``--nproc`` (what each rank is started with), the vehicle as ``vehicle``."""
    parts = ["--vehicle", vehicle, "-o", args.output]
    if args.init:
        parts += ["--init", display(resolve(args.init))]
    if args.resume:
        parts.append("--resume")
    if args.config:
        parts += ["--config", args.config]
    for s in args.set:
        parts += ["--set", s]
    if args.seed is not None:
        parts += ["--seed", str(args.seed)]
    if args.device != "cpu":
        parts += ["--device", args.device]
    return parts


def run(args: argparse.Namespace) -> int:
    from ..evaluate import BENCHMARK
    from ..policy.export import CKPT_NAME
    from ..train import distributed
    from ..train.config import TrainConfig, load_config, set_value
    from ..train.report import CURVE_NAME, config_differences, plot_training_curve, write_readme
    from ..train.runner import Trainer, rank_config, saved_config

    device = check_device(args.device)
    if args.nproc < 1:
        raise InputError(f"--nproc {args.nproc}: expected a positive number of ranks")
    vehicle = vehicle_from_args(args.vehicle)
    out = resolve(args.output) if args.resume else Path(args.output)
    if args.resume:
        if not (out / CKPT_NAME).is_file():
            raise InputError(f"--resume: no {CKPT_NAME} in {args.output}")
        cfg = saved_config(out / CKPT_NAME)
        for s in args.set:
            set_value(cfg, s)
        cfg.validate()
    else:
        if (out / CKPT_NAME).exists():
            raise InputError(f"-o {args.output}: already holds a policy (use --resume to continue it, or another -o)")
        cfg = load_config(args.config, args.set)
    if args.seed is not None:
        cfg.seed = args.seed
    if args.init:
        if args.resume:
            raise InputError("--init with --resume: a resumed run continues from its own checkpoint")
        cfg.init = str(resolve(args.init))
    if args.nproc != 1 and not distributed.under_launcher():
        rank_config(cfg, distributed.Ranks(world_size=args.nproc))  # the split is checked before any rank starts
        worker_args = train_arguments(args, args.vehicle) + (["--json"] if args.json else [])
        return distributed.launch(args.nproc, worker_args)
    ranks = distributed.start(device)
    trainer = Trainer(vehicle, cfg, out, device=ranks.device, command=command_line(args, ranks.world_size),
                      ranks=ranks)
    if args.resume:
        trainer.resume()

    start = time.perf_counter()
    log_lines = not console.is_terminal
    columns = (TextColumn("[bold]{task.description}"), BarColumn(), TextColumn("{task.fields[info]}"),
               TimeElapsedColumn())
    quiet = args.json or not ranks.main  # one rank reports
    with Progress(*columns, console=console, disable=quiet or log_lines) as progress:
        task = progress.add_task("train", total=cfg.total_frames, completed=trainer.state.frames, info="")

        def show(row: dict) -> None:
            med = row["fig8_normal_med"]
            info = (f"it {row['iteration']}  {row['frames'] / 1e6:.1f} M frames  {row['fps']:,.0f} f/s  "
                    f"reward {row['mean_reward']:.2f}  ep len {row['episode_length']:.0f}  "
                    f"err {row['tracking_error']:.3f} m" + ("" if math.isnan(med) else f"  fig8 MED {med:.3f} m"))
            progress.update(task, completed=row["frames"], info=info)
            if log_lines and not quiet:
                console.print(f"[{time.perf_counter() - start:7.0f} s] {info}", soft_wrap=True)

        state = trainer.train(on_iteration=show)
    distributed.stop(ranks)
    if not ranks.main:
        return 0

    results = None
    if cfg.final_eval:
        with Progress(console=console, transient=True, disable=args.json or log_lines) as progress:
            task = progress.add_task("eval", total=len(BENCHMARK))
            res = trainer.evaluate(progress=lambda label: progress.update(task, description=f"eval: {label}",
                                                                          advance=1))
        results = {trainer.name: res}
    plot_training_curve(state.rows, out / CURVE_NAME, f"{trainer.name} ({vehicle.name})")
    write_readme(out, trainer.name, trainer.command, vehicle.name, state.frames, state.iteration, state.wall_time, results,
                 config_differences(cfg.to_dict(), TrainConfig().to_dict()), init=trainer.init_provenance)
    if args.json:
        print_json({"output": str(out), "iterations": state.iteration, "frames": state.frames,
                    "wall_time_s": state.wall_time,
                    "eval": {r.case.label: r.summary.to_dict() for r in results[trainer.name]} if results else None})
        return 0
    console.print(f"trained {state.iteration} iterations, {state.frames / 1e6:.1f} M frames in "
                  f"{seconds_to_minutes(state.wall_time):.1f} min -> {display(out)}")
    if results:
        table = Table(title=f"sfdeploy eval of {trainer.name} — vehicle {vehicle.name}")
        for col in ("case", "MED x-y (m), mean (std)", "MED 3-D (m)", "z mean (m)", "max error (m)", "failures"):
            table.add_column(col, justify="left" if col == "case" else "right")
        for r in results[trainer.name]:
            s = r.summary
            z = "-" if s.failures == s.trials else f"{s.z_mean:+.3f}"
            table.add_row(r.case.label, s.format(), s.format_3d(), z, f"{s.max_error:.3f}", f"{s.failures}/{s.trials}")
        console.print(table)
        if any(r.summary.failures for r in results[trainer.name]):
            return 3
    return 0
