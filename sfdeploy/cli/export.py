"""``sfdeploy export POLICY --platform air -o DIR``: the bundle a PX4 vehicle's companion computer flies."""

from __future__ import annotations

import argparse
from pathlib import Path

from rich.table import Table

from ..errors import InputError
from ..paths import CALIBRATION_DIR, resolve
from .common import console, print_json, vehicle_from_args

PLATFORMS = {"air": CALIBRATION_DIR / "air.yaml"}


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("export", help="export a policy for a platform (air: PX4 over MAVLink)",
                       description="Write the TorchScript policy, its metadata, the platform's vehicle model and the "
                                   "thrust mapping to PX4 normalised thrust into one directory, then load it back and "
                                   "check it gives finite actions.")
    p.add_argument("policy", help="policy bundle directory (with checkpoint.pt) or an sfdeploy checkpoint.pt")
    p.add_argument("--platform", choices=sorted(PLATFORMS), required=True, help="target platform")
    p.add_argument("-o", "--out", required=True, help="bundle directory to write")
    p.add_argument("--vehicle", default=None, help="the platform's vehicle model (default: calibration/air.yaml)")
    p.add_argument("--retarget", action="store_true",
                   help="accept a policy trained for another vehicle by scaling its thrust with the mass ratio")
    p.add_argument("--json", action="store_true", help="print the result as JSON")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from ..policy.checkpoint import actor_from_checkpoint, load_checkpoint
    from ..px4.bundle import check_bundle, retarget_metadata, write_air_bundle

    vehicle = vehicle_from_args(args.vehicle or str(PLATFORMS[args.platform]))
    src = resolve(args.policy)
    ckpt = src / "checkpoint.pt" if src.is_dir() else src
    if not ckpt.is_file() or ckpt.suffix != ".pt":
        raise InputError(f"policy {args.policy}: expected a bundle directory with checkpoint.pt or a checkpoint.pt")
    data = load_checkpoint(ckpt)
    meta = data["metadata"]
    if meta.vehicle.name != vehicle.name:
        if not args.retarget:
            raise InputError(f"policy {meta.name} was trained for {meta.vehicle.name} ({meta.vehicle.mass * 1000:.0f} g), "
                             f"not for {vehicle.name} ({vehicle.mass * 1000:.0f} g): train one for it (sfdeploy train "
                             f"--vehicle calibration/air.yaml) or pass --retarget to scale its thrust by mass")
        meta = retarget_metadata(meta, vehicle)
    out = write_air_bundle(Path(args.out), meta, actor_from_checkpoint(data), vehicle, extra=data.get("extra"))
    check = check_bundle(out)
    if args.json:
        print_json({"bundle": str(out), "policy": meta.name, "vehicle": vehicle.name,
                    "retargeted": "retargeted" in meta.provenance, "check": check})
        return 0
    t = Table(title=f"bundle {out}/ — {meta.name} for {vehicle.name}", show_header=False)
    t.add_row("files", "policy.ts, metadata.json, checkpoint.pt, vehicle.yaml, px4_thrust.yaml")
    if "retargeted" in meta.provenance:
        r = meta.provenance["retargeted"]
        t.add_row("retargeted", f"from {r['from_vehicle']}: thrust x {r['thrust_scale']:.2f} (not trained on this vehicle)")
    t.add_row("check", f"{check['samples']} random observations -> finite actions in "
                       f"[{check['action_min']:.3f}, {check['action_max']:.3f}]")
    t.add_row("hover at figure8 start", f"{check['hover_thrust_N']:.2f} N (weight {check['weight_N']:.2f} N) -> PX4 thrust "
                                        f"{check['hover_px4_thrust']:.4f} (MPC_THR_HOVER {check['px4_hover_thrust']:.4f})")
    console.print(t)
    console.print(f"fly it: sfdeploy fly --link mavlink:udpin:0.0.0.0:14540 --policy {out}/ --traj figure8")
    return 0
