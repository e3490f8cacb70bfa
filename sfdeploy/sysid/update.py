"""Write fitted values into a vehicle model file, keeping every other field and recording provenance.

A :class:`~sfdeploy.sysid.report.FitValue` names the field it sets: ``k_f``, ``k_m``,
``motor_time_constant``, ``motor_time_constant_down``, ``thrust_map`` (its ``field_value`` is the
map's YAML form) or one inertia entry ``inertia[i][j]`` (set symmetrically). Values marked not
excited are skipped. Each written field gets ``provenance[field] = {source, date, method, value, std}``.
With a fitted thrust map the ``max_rotor_speed`` is set to sqrt(thrust(c = 1, nominal battery) / k_f),
the speed the simulator's motor model reaches at full command.
"""

from __future__ import annotations

import math
import re
from pathlib import Path

import torch

from ..errors import InputError
from ..vehicle import VehicleModel, load_vehicle, save_vehicle
from ..vehicle.model import vehicle_from_dict
from .report import FitReport

_INERTIA = re.compile(r"^inertia\[([012])\]\[([012])\]$")
SCALAR_FIELDS = ("k_f", "k_m", "motor_time_constant", "motor_time_constant_down", "mass")


def apply_report(base: VehicleModel, reports: list[FitReport], mass: float | None = None,
                 name: str | None = None) -> tuple[VehicleModel, list[str]]:
    """A copy of ``base`` with every excited, field-bearing value of ``reports`` written in; returns the
    model and the fields written. ``mass`` (kg, given by the user) is written too."""
    d = base.to_dict()
    J = [list(r) for r in base.inertia]
    prov = dict(d.get("provenance") or {})
    written: list[str] = []
    for rep in reports:
        for v in rep.values:
            if v.field is None or not v.excited:
                continue
            entry = {**rep.provenance(v), "value": v.field_value if v.field_value is not None else float(v.value)}
            if v.std is not None and math.isfinite(v.std):
                entry["std"] = float(v.std)
            m = _INERTIA.match(v.field)
            if m:
                i, j = int(m.group(1)), int(m.group(2))
                J[i][j] = J[j][i] = float(v.value)
            elif v.field == "thrust_map":
                if v.field_value is None:
                    continue
                d["thrust_map"] = v.field_value
            elif v.field in SCALAR_FIELDS:
                d[v.field] = float(v.value)
            else:
                raise ValueError(f"unknown vehicle field {v.field!r}")
            prov[v.field] = entry
            written.append(v.field)
    if mass is not None:
        d["mass"] = float(mass)
        prov["mass"] = {"source": "command line", "date": reports[0].date if reports else "", "method": "given"}
        written.append("mass")
    if any(w.startswith("inertia") for w in written):
        diagonal = all(J[i][j] == 0.0 for i in range(3) for j in range(3) if i != j)
        d["inertia"] = [J[0][0], J[1][1], J[2][2]] if diagonal else J
    if "thrust_map" in written or "k_f" in written:
        d["max_rotor_speed"] = _max_rotor_speed(d)
    d["provenance"] = prov
    if name:
        d["name"] = name
    try:
        return vehicle_from_dict(d), written
    except InputError as e:
        raise InputError(f"the fitted values do not make a valid vehicle: {e}") from None


def _max_rotor_speed(d: dict) -> float:
    from ..vehicle import ThrustMap

    tm = ThrustMap.from_dict(d["thrust_map"], simpleflight_full_thrust=d["k_f"] * d["max_rotor_speed"] ** 2)
    if tm.kind == "simpleflight":
        return float(d["max_rotor_speed"])
    full = float(tm.thrust(torch.tensor(1.0, dtype=torch.float64), d["battery"]["nominal_voltage"]))
    return math.sqrt(full / d["k_f"])


def write_vehicle(reports: list[FitReport], *, vehicle: str | Path | None, update: bool, out: str | Path | None,
                  template: str | Path, mass: float | None, header: str) -> tuple[Path, list[str]] | None:
    """Apply ``reports`` and save: ``--vehicle X --update`` rewrites X; ``-o new.yaml`` writes a new file
    starting from ``vehicle`` (if given) or ``template``. Returns (path, fields written), None if neither."""
    if update and vehicle is None:
        raise InputError("`update` needs `vehicle` FILE (the vehicle file to update)")
    if not update and out is None:
        return None
    if update and out is not None:
        raise InputError("give either `vehicle` FILE `update` or `out` NEW.yaml, not both")
    src = Path(vehicle) if vehicle is not None else Path(template)
    base = load_vehicle(src)
    dest = src if update else Path(out)
    if dest.suffix.lower() not in (".yaml", ".yml"):
        raise InputError(f"-o {dest}: a vehicle file must end in .yaml")
    model, written = apply_report(base, reports, mass=mass, name=None if update else dest.stem)
    if not update:
        model = model.with_changes(description=f"{base.name} with {', '.join(written) or 'nothing'} fitted "
                                               f"by sfdeploy calibrate")
    save_vehicle(model, dest, header=header)
    return dest, written
