"""Trained policies beside the released one: the seven `sfdeploy eval` cases on the SimpleFlight
Crazyflie, the selective-DR experiment (every policy on a vehicle whose k_f is 30 % above the
model it believes), and the figure-eight normal MED against training frames of each run.

    python bench/trained_policies.py [--policies simpleflight_released,crazyflie21_trained,...] [--write]

``--write`` puts the tables into the ``## Trained policies`` section of docs/benchmarks.md and the
curve into docs/img/trained_fig8_med.png.
"""

from __future__ import annotations

import argparse
import csv
import json
from pathlib import Path

import numpy as np
import torch

from benchdoc import DOC, machine_line, write_section
from sfdeploy.control import GeometricController, PolicyController
from sfdeploy.evaluate import BENCHMARK, CaseResult, evaluate
from sfdeploy.paths import CALIBRATION_DIR, REPO_ROOT
from sfdeploy.plots import save_figure
from sfdeploy.policy import load_policy
from sfdeploy.train.report import eval_table_markdown
from sfdeploy.vehicle import load_vehicle

SECTION = "## Trained policies"
POLICIES = REPO_ROOT / "policies"
CURVE = DOC.parent / "img" / "trained_fig8_med.png"
NOMINAL = CALIBRATION_DIR / "crazyflie21_simpleflight.yaml"
KF130 = CALIBRATION_DIR / "crazyflie21_simpleflight_kf130.yaml"


def provenance_line(name: str) -> str:
    """'name: frames, wall time, DR' from a bundle's metadata (a released policy has no training record)."""
    meta = json.loads((POLICIES / name / "metadata.json").read_text())
    prov = meta.get("provenance", {})
    if "frames" not in prov:
        return f"- `{name}`: {prov.get('source', 'imported')}"
    cfg = prov.get("config", {})
    hidden = "x".join(str(h) for h in cfg.get("actor_hidden", [])[:1]) + f"x{len(cfg.get('actor_hidden', []))}"
    h, rem = divmod(int(prov["wall_time_s"]), 3600)
    return (f"- `{name}`: {prov['frames'] / 1e6:.1f} M frames, {prov['iterations']} PPO iterations, wall time "
            f"{h} h {rem // 60:02d} min, networks {hidden}, DR {cfg.get('dr') or 'none'}; command in "
            f"`policies/{name}/README.md`")


def med_curve(names: list[str], released_med: float | None) -> Path:
    """Figure-eight normal MED (periodic evaluation during training) against frames, one line per run."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7.5, 4.2))
    for i, name in enumerate(names):
        path = POLICIES / name / "metrics.csv"
        if not path.is_file():
            continue
        rows = [r for r in csv.DictReader(path.open()) if r["fig8_normal_med"] not in ("", "nan")]
        frames = np.array([float(r["frames"]) for r in rows]) / 1e6
        med = np.array([float(r["fig8_normal_med"]) for r in rows])
        ok = np.isfinite(med)
        ax.semilogy(frames[ok], med[ok], f"C{i}o-", ms=3, lw=1.0, label=name)
        if (~ok).any():
            ax.plot(frames[~ok], np.full((~ok).sum(), 1.0), f"C{i}x", ms=5)
    if released_med is not None:
        ax.axhline(released_med, color="k", lw=0.8, ls=":", label=f"simpleflight_released ({released_med:.3f} m)")
    ax.axhline(0.05, color="0.5", ls="--", lw=0.8, label="0.05 m")
    ax.set_xlabel("training frames [M]")
    ax.set_ylabel("figure-eight normal MED [m] (x at 1 m: failed)")
    ax.grid(alpha=0.3, which="both")
    ax.legend(fontsize=8)
    ax.set_title("figure-eight normal MED during training (crazyflie21_simpleflight)")
    return save_figure(fig, CURVE)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--policies", default="simpleflight_released,crazyflie21_trained,crazyflie21_trained_no_dr")
    ap.add_argument("--write", action="store_true", help="write the section and the curve")
    args = ap.parse_args()
    torch.set_num_threads(1)
    names = args.policies.split(",")
    nominal, kf130 = load_vehicle(NOMINAL), load_vehicle(KF130)
    controllers = {n: PolicyController(load_policy(POLICIES / n)) for n in names}

    on_nominal: dict[str, list[CaseResult]] = {n: evaluate(c, nominal, BENCHMARK) for n, c in controllers.items()}
    on_nominal["geometric (SE3) baseline"] = evaluate(GeometricController(nominal), nominal, BENCHMARK)
    on_kf130 = {n: evaluate(c, kf130, BENCHMARK, calibration=nominal) for n, c in controllers.items()}

    table_nominal = eval_table_markdown(on_nominal)
    table_kf130 = eval_table_markdown(on_kf130)
    print(table_nominal, "\n\n", table_kf130, sep="")
    if not args.write:
        return
    released = next((r.summary for r in on_nominal.get("simpleflight_released", []) if r.case.label == "figure8 normal"),
                    None)
    med_curve([n for n in names if n != "simpleflight_released"], released.mean if released else None)
    body = "\n".join([
        SECTION, "",
        f"`python bench/trained_policies.py --write`: {machine_line(1)}. MED in m, mean (std) over laps or seeds, "
        "as `sfdeploy eval` prints it; `fail`: every trial crashed or left the reference by more than 1 m.", "",
        *[provenance_line(n) for n in names], "",
        "The SimpleFlight Crazyflie (`sfdeploy eval --policy policies/NAME`):", "",
        table_nominal, "",
        "Selective DR (the paper's Table IV): the vehicle's k_f is 30 % above the model every policy and the "
        "thrust mapping believe (`sfdeploy eval --vehicle calibration/crazyflie21_simpleflight_kf130.yaml "
        "--calibration calibration/crazyflie21_simpleflight.yaml --policy policies/NAME`):", "",
        table_kf130, "",
        f"![figure-eight normal MED against training frames]({CURVE.relative_to(DOC.parent).as_posix()})",
    ])
    write_section(SECTION, body)
    print(f"written to {DOC} and {CURVE}")


if __name__ == "__main__":
    main()
