"""``sfdeploy policy``: import the released SimpleFlight checkpoint, export bundles, inspect them."""

from __future__ import annotations

import argparse

from rich.table import Table

from ..paths import DEFAULT_POLICY, DEFAULT_VEHICLE, SIMPLEFLIGHT_CHECKPOINT, display, resolve
from ..policy import load_policy
from ..policy.export import checked_export
from ..policy.checkpoint import actor_from_checkpoint, load_checkpoint
from ..policy.simpleflight_import import import_simpleflight
from ..units import kilograms_to_grams
from .common import add_trust_arg, console, print_json, vehicle_from_args


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("policy", help="import, export and inspect policies")
    ps = p.add_subparsers(dest="policy_command", metavar="ACTION", required=True)
    imp = ps.add_parser("import", help="convert the SimpleFlight deploy.pt into an sfdeploy bundle")
    imp.add_argument("checkpoint", nargs="?", default=str(SIMPLEFLIGHT_CHECKPOINT), help="path of deploy.pt")
    imp.add_argument("--vehicle", default=str(DEFAULT_VEHICLE), help="the vehicle it was trained for")
    imp.add_argument("-o", "--out", default=str(DEFAULT_POLICY), help="bundle directory to write")
    imp.set_defaults(func=run_import)
    exp = ps.add_parser("export", help="export an sfdeploy checkpoint.pt to a bundle (TorchScript + metadata)")
    exp.add_argument("checkpoint", help="sfdeploy checkpoint.pt")
    exp.add_argument("-o", "--out", required=True, help="bundle directory to write")
    exp.set_defaults(func=run_export)
    info = ps.add_parser("info", help="show a policy's metadata (read from checkpoint.pt: no code runs)")
    info.add_argument("policy", nargs="?", default=str(DEFAULT_POLICY))
    info.add_argument("--json", action="store_true")
    add_trust_arg(info)
    info.set_defaults(func=run_info)


def run_import(args: argparse.Namespace) -> int:
    vehicle = vehicle_from_args(args.vehicle)
    meta, actor = import_simpleflight(resolve(args.checkpoint), vehicle)
    meta.provenance["command"] = (f"sfdeploy policy import {display(args.checkpoint)} --vehicle {display(args.vehicle)} "
                                  f"-o {display(args.out)}")
    out, diff = checked_export(args.out, meta, actor)
    console.print(f"imported {args.checkpoint} (sha256 {meta.provenance['sha256'][:12]}…, "
                  f"{'matches' if meta.provenance['sha256_matches_release'] else 'differs from'} the release)")
    console.print(f"bundle: {out}/ (policy.ts, metadata.json, checkpoint.pt)")
    console.print(_export_line(diff))
    return 0


def _export_line(diff: float) -> str:
    return f"TorchScript vs network: max |action difference| {diff:.1e} on 10,000 random observations"


def run_export(args: argparse.Namespace) -> int:
    data = load_checkpoint(resolve(args.checkpoint))
    out, diff = checked_export(args.out, data["metadata"], actor_from_checkpoint(data), extra=data.get("extra"))
    console.print(f"bundle: {out}/ (policy.ts, metadata.json, checkpoint.pt)")
    console.print(_export_line(diff))
    return 0


def run_info(args: argparse.Namespace) -> int:
    pol = load_policy(resolve(args.policy), trust_torchscript=args.trust_torchscript)
    m = pol.metadata
    if args.json:
        print_json(m.to_dict())
        return 0
    t = Table(title=f"policy {m.name} ({pol.path})", show_header=False)
    t.add_row("observation", f"{m.observation.dim}: " + ", ".join(f"{x['name']}[{x['size']}]" for x in m.observation.layout()))
    t.add_row("action", f"rates a*{m.action.max_rate:.4f} rad/s; thrust clamp((a3+1)/2, 0, {m.action.thrust_clip}) * "
              f"{m.action.thrust_full_scale:.4f} N")
    t.add_row("network", f"actor {m.hidden}, ELU + LayerNorm, tanh output")
    t.add_row("control period", f"{m.control_period} s")
    t.add_row("vehicle", f"{m.vehicle.name} ({kilograms_to_grams(m.vehicle.mass):.1f} g)")
    for k, v in m.provenance.items():
        t.add_row(k, str(v))
    console.print(t)
    return 0
