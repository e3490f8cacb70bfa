"""What a sweep leaves for people: the ablation table in the paper's layout (one row per configuration,
one column per benchmark case, x-y MED mean (std) over seeds in m, ``inf`` where a seed's flight failed)
as Markdown and CSV, every trial's numbers as CSV, and the figure-eight MED against training frames."""

from __future__ import annotations

import csv
import math
from pathlib import Path

import numpy as np

from ..plots import _pyplot

TABLE_MD, TABLE_CSV, TRIALS_CSV, PLOT_NAME = "table.md", "table.csv", "trials.csv", "med_vs_frames.png"


def configuration_label(factors: dict) -> str:
    return ", ".join(f"{k}={v}" for k, v in factors.items())


def aggregate(results: list[dict]) -> list[dict]:
    """Per configuration (in the order first seen): factors, seeds, and per case the MED mean and std over
    the seeds (mean inf when any seed failed; ``completed_mean`` over the seeds that did not), failures."""
    groups: dict[str, list[dict]] = {}
    for r in results:
        groups.setdefault(configuration_label(r["factors"]), []).append(r)
    rows = []
    for runs in groups.values():
        cases = {}
        for label in runs[0]["cases"]:
            meds = np.array([float(r["cases"][label]) for r in runs])
            ok = meds[np.isfinite(meds)]
            failed = int(len(meds) - len(ok))
            cases[label] = {"mean": float(ok.mean()) if not failed else math.inf,
                            "std": float(ok.std()) if len(ok) else math.inf,
                            "completed_mean": float(ok.mean()) if len(ok) else math.inf,
                            "failed": failed, "seeds": len(meds)}
        rows.append({"factors": runs[0]["factors"], "seeds": [r["seed"] for r in runs],
                     "frames": int(np.mean([r["frames"] for r in runs])), "cases": cases,
                     "errors": [r["error"] for r in runs if r["error"]]})
    return rows


def format_cell(c: dict) -> str:
    """``0.047 (0.003)``; ``inf (1/3 failed)`` when some seeds failed; ``inf`` when all did."""
    if c["failed"] == c["seeds"]:
        return "inf"
    if c["failed"]:
        return f"inf ({c['failed']}/{c['seeds']} failed)"
    return f"{c['mean']:.3f} ({c['std']:.3f})"


def table_markdown(name: str, rows: list[dict]) -> str:
    """The ablation table: a column per factor, then a column per case."""
    factors, cases = list(rows[0]["factors"]), list(rows[0]["cases"])
    seeds = sorted({len(r["seeds"]) for r in rows})
    lines = [f"# {name}", "",
             f"x-y MED in m, mean (std) over {'/'.join(map(str, seeds))} seeds per configuration, simulator "
             "(`sfdeploy eval` cases); `inf`: the flight failed.", "",
             "| " + " | ".join(factors + cases) + " |", "|" + "---|" * (len(factors) + len(cases))]
    for r in rows:
        lines.append("| " + " | ".join([str(r["factors"][f]) for f in factors] +
                                       [format_cell(r["cases"][c]) for c in cases]) + " |")
    errors = [e for r in rows for e in r["errors"]]
    if errors:
        lines += ["", "Trials that ended in an error (scored inf):", ""] + [f"- {e}" for e in errors]
    return "\n".join(lines) + "\n"


def write_report(out: str | Path, name: str, results: list[dict]) -> list[Path]:
    """table.md, table.csv (one row per configuration and case), trials.csv (one per trial and case) and
    med_vs_frames.png in ``out``."""
    d = Path(out)
    rows = aggregate(results)
    (d / TABLE_MD).write_text(table_markdown(name, rows))
    factors = list(rows[0]["factors"])
    with open(d / TABLE_CSV, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(factors + ["case", "med_mean_m", "med_std_m", "completed_mean_m", "failed", "seeds", "frames"])
        for r in rows:
            for case, c in r["cases"].items():
                w.writerow([r["factors"][k] for k in factors] +
                           [case, c["mean"], c["std"], c["completed_mean"], c["failed"], c["seeds"], r["frames"]])
    with open(d / TRIALS_CSV, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(factors + ["seed", "case", "med_m", "frames", "wall_time_s", "error"])
        for t in results:
            for case, med in t["cases"].items():
                w.writerow([t["factors"][k] for k in factors] +
                           [t["seed"], case, med, t["frames"], t["wall_time_s"], t["error"] or ""])
    plot_med_vs_frames(results, d / PLOT_NAME, name)
    return [d / n for n in (TABLE_MD, TABLE_CSV, TRIALS_CSV, PLOT_NAME)]


def plot_med_vs_frames(results: list[dict], out: Path, title: str) -> Path:
    """Figure-eight normal MED of the periodic evaluations against training frames, mean over the seeds
    of each configuration (log scale); crosses where every seed of a configuration failed."""
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(7.5, 4.5))
    groups: dict[str, list[dict]] = {}
    for r in results:
        groups.setdefault(configuration_label(r["factors"]), []).append(r)
    for i, (label, runs) in enumerate(groups.items()):
        points: dict[int, list[float]] = {}
        for r in runs:
            for frames, med in r["curve"]:
                points.setdefault(int(frames), []).append(float(med))
        if not points:
            continue
        frames = np.array(sorted(points), dtype=float)
        meds = [np.array(points[int(f)]) for f in frames]
        ok = np.array([np.isfinite(m).all() for m in meds])
        mean = np.array([m.mean() if np.isfinite(m).all() else np.nan for m in meds])
        if ok.any():
            ax.semilogy(frames[ok] / 1e6, mean[ok], "o-", color=f"C{i % 10}", ms=3, lw=1.0, label=label)
        if (~ok).any():
            ax.plot(frames[~ok] / 1e6, np.full((~ok).sum(), 1.0), "x", color=f"C{i % 10}", ms=5)
    ax.set_xlabel("training frames [M]")
    ax.set_ylabel("figure-eight normal MED [m] (x: a seed failed)")
    ax.set_title(title)
    ax.grid(alpha=0.3, which="both")
    if ax.get_legend_handles_labels()[0]:
        ax.legend(fontsize=7, loc="upper right")
    fig.tight_layout()
    fig.savefig(out, dpi=110)
    plt.close(fig)
    return out
