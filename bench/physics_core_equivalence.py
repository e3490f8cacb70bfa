"""Numbers that a refactor of the physics must not change: before/after, equal to 3 significant digits.

Runs, against the checkout it is started from (``PYTHONPATH`` decides which one):
- ``sfdeploy eval --json``: the released policy's seven benchmark cases and the SE(3) baseline;
- ``sfdeploy model check jana00.usd --vehicle calibration/cf21_imrclab.yaml --json``: one-step residuals,
  held-out RMS, open loop, the k_f nuisance, the best set of effects, every candidate's fitted parameters;
- ``sfdeploy calibrate thrust-stand cf21_eckart1.csv --mass 0.0347 --json`` and
  ``sfdeploy calibrate flight jana00.usd --mass 0.0347 --json``.

Every number is flattened to a dotted key (words such as the top candidate are kept as text and must be equal).

    python bench/physics_core_equivalence.py -o /tmp/before.json                  # record
    python bench/physics_core_equivalence.py -o /tmp/after.json --compare /tmp/before.json
    python bench/physics_core_equivalence.py --table /tmp/before.json /tmp/after.json   # markdown rows

``--compare`` exits 1 and lists every key that differs in its first 3 significant digits.
"""

from __future__ import annotations

import argparse
import json
import math
import subprocess
import sys
import tempfile
from pathlib import Path

REFERENCE = Path(__file__).resolve().parents[1].parent / "shared" / "reference" / "imrclab"
JANA00 = REFERENCE / "flights" / "jana00.usd"
ECKART1 = REFERENCE / "thrust_stand" / "cf21_eckart1.csv"
IGNORED = ("elapsed_s", "command", "date", "log", "plots", "source", "path", "out", "vehicle_file", "title")


def _sfdeploy(*args: str) -> dict:
    out = subprocess.run([sys.executable, "-m", "sfdeploy.cli.main", *args, "--json"], capture_output=True,
                         text=True, timeout=1200)
    if out.returncode != 0:
        raise SystemExit(f"sfdeploy {' '.join(args)} failed: {out.stderr.strip().splitlines()[-1:]}")
    return json.loads(out.stdout)


def _flatten(x, key: str, into: dict) -> None:
    if isinstance(x, dict):
        for k, v in x.items():
            if k not in IGNORED:
                _flatten(v, f"{key}.{k}" if key else str(k), into)
    elif isinstance(x, list):
        for i, v in enumerate(x):
            name = _item_name(v) or str(i)
            _flatten(v, f"{key}[{name}]", into)
    elif isinstance(x, bool) or x is None or isinstance(x, str):
        into[key] = x
    elif isinstance(x, (int, float)):
        into[key] = float(x)


def _item_name(v) -> str | None:
    """A list item's own name (a candidate's, a set of effects' joined names), so that order does not matter."""
    if isinstance(v, dict) and isinstance(v.get("name"), str):
        return v["name"]
    if isinstance(v, dict) and isinstance(v.get("effects"), list):
        return "+".join(sorted(map(str, v["effects"]))) or "none"
    return None


def measure() -> dict:
    """Every number of the four commands, by dotted key."""
    into: dict = {}
    with tempfile.TemporaryDirectory() as tmp:
        _flatten(_sfdeploy("eval"), "eval", into)
        _flatten(_sfdeploy("model", "check", str(JANA00), "--vehicle", "calibration/cf21_imrclab.yaml"),
                 "model_check_jana00", into)
        _flatten(_sfdeploy("calibrate", "thrust-stand", str(ECKART1), "--mass", "0.0347", "-o",
                           f"{tmp}/stand.yaml"), "calibrate_eckart1", into)
        _flatten(_sfdeploy("calibrate", "flight", str(JANA00), "--mass", "0.0347", "-o", f"{tmp}/flight.yaml"),
                 "calibrate_flight_jana00", into)
    return into


def same_3_digits(a, b) -> bool:
    """Equal words, or numbers equal in their first 3 significant digits (values below 1e-12 count as 0)."""
    if not (isinstance(a, float) and isinstance(b, float)):
        return a == b
    if math.isnan(a) or math.isnan(b):
        return math.isnan(a) and math.isnan(b)
    if abs(a) < 1e-12 and abs(b) < 1e-12:
        return True
    return f"{a:.2e}" == f"{b:.2e}" or abs(a - b) <= 5e-4 * max(abs(a), abs(b))


def _ignored(key: str) -> bool:
    """A key recorded before a field joined IGNORED."""
    return any(part.split("[")[0] in IGNORED for part in key.split("."))


def differences(before: dict, after: dict) -> list[str]:
    keys = sorted(k for k in set(before) | set(after) if not _ignored(k))
    return [f"{k}: {before.get(k, '(missing)')} -> {after.get(k, '(missing)')}" for k in keys
            if k not in before or k not in after or not same_3_digits(before[k], after[k])]


def table(before: dict, after: dict, prefixes: tuple[str, ...]) -> str:
    rows = ["| quantity | before | after | equal to 3 digits |", "|---|---|---|---|"]
    for k in sorted(before):
        if k.startswith(prefixes) and k in after:
            b, a = before[k], after[k]
            fmt = (lambda x: f"{x:.4g}") if isinstance(b, float) else str
            rows.append(f"| {k} | {fmt(b)} | {fmt(a) if isinstance(a, float) or a is None else a} | "
                        f"{'yes' if same_3_digits(b, a) else '**no**'} |")
    return "\n".join(rows)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("-o", "--out", help="write the numbers here (JSON)")
    ap.add_argument("--compare", help="a JSON written before: list what differs, exit 1 if anything does")
    ap.add_argument("--table", nargs=2, metavar=("BEFORE", "AFTER"), help="print markdown rows of two JSONs")
    ap.add_argument("--keys", default="eval.,model_check_jana00.top_candidate,model_check_jana00.best_set,"
                    "model_check_jana00.k_f,calibrate_", help="key prefixes for --table (comma-separated)")
    args = ap.parse_args()
    if args.table:
        before, after = (json.loads(Path(p).read_text()) for p in args.table)
        print(table(before, after, tuple(args.keys.split(","))))
        bad = differences(before, after)
        print(f"\n{len(before)} numbers compared, {len(bad)} differ in 3 significant digits")
        return
    now = measure()
    if args.out:
        Path(args.out).write_text(json.dumps(now, indent=1, sort_keys=True))
    print(f"{len(now)} numbers measured")
    if args.compare:
        bad = differences(json.loads(Path(args.compare).read_text()), now)
        for line in bad:
            print("differs:", line)
        print(f"{len(bad)} of {len(now)} differ in 3 significant digits")
        sys.exit(1 if bad else 0)


if __name__ == "__main__":
    main()
