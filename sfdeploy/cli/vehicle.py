"""``sfdeploy vehicle``: check and show vehicle model files."""

from __future__ import annotations

import argparse

from rich.table import Table

from ..paths import resolve
from .common import console, print_json, vehicle_from_args


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("vehicle", help="check or show a vehicle model file")
    p.add_argument("file", help="vehicle YAML, e.g. calibration/crazyflie21_simpleflight.yaml")
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    v = vehicle_from_args(args.file)
    derived = {"weight_N": v.weight, "motor_thrust_max_N": v.motor_thrust_max(),
               "max_collective_thrust_N": v.max_collective_thrust(),
               "thrust_to_weight": v.max_collective_thrust() / v.weight, "hover_command": v.hover_command()}
    if args.json:
        print_json({"file": str(resolve(args.file)), **v.to_dict(), "derived": derived})
        return 0
    t = Table(title=f"{v.name} — {resolve(args.file)} (valid)", show_header=False)
    rows = [("mass", f"{v.mass:.4g} kg"), ("inertia diag", ", ".join(f"{v.inertia[i][i]:.3g}" for i in range(3)) + " kg m^2"),
            ("arm", f"{v.arm_length:.4g} m"), ("k_f", f"{v.k_f:.4g} N/(rad/s)^2"), ("k_m", f"{v.k_m:.4g} N m/(rad/s)^2"),
            ("motor time constant", f"{v.motor_time_constant:.4g} s"), ("thrust map", v.thrust_map.kind),
            ("rate controller", f"{v.rate_controller.kind} at {v.rate_controller.rate_hz:g} Hz"),
            ("effects", ", ".join(v.effects) or "none"),
            ("max collective thrust", f"{derived['max_collective_thrust_N']:.4f} N "
                                      f"(thrust/weight {derived['thrust_to_weight']:.2f})"),
            ("hover command", f"{derived['hover_command'] * 100:.1f} %")]
    for k, val in rows:
        t.add_row(k, val)
    console.print(t)
    return 0
