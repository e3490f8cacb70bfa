"""What a training run leaves for people: the training-curve PNG, the eval table, the bundle README."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from ..evaluate import CaseResult, error_rows
from ..plots import _pyplot

CURVE_NAME = "training_curve.png"


def plot_training_curve(rows: list[dict], out: str | Path, title: str) -> Path:
    """Mean step reward and episode length, and figure-eight normal MED (log scale), against training frames."""
    plt = _pyplot()
    frames = np.array([r["frames"] for r in rows], dtype=float) / 1e6
    fig, (ax0, ax1) = plt.subplots(1, 2, figsize=(11, 4.2))
    ax0.plot(frames, [r["mean_reward"] for r in rows], "C0", lw=1.0, label="mean step reward")
    ax0.set_xlabel("training frames [M]")
    ax0.set_ylabel("mean step reward")
    ax0.grid(alpha=0.3)
    axl = ax0.twinx()
    axl.plot(frames, [r["episode_length"] for r in rows], "C2", lw=0.8, alpha=0.7, label="episode length")
    axl.set_ylabel("episode length [steps]", color="C2")
    ax0.set_title(title)
    med = np.array([r["fig8_normal_med"] for r in rows], dtype=float)
    ok = np.isfinite(med)
    failed = ~ok & ~np.isnan(med)
    if ok.any():
        ax1.semilogy(frames[ok], med[ok], "C3o-", ms=3, lw=1.0, label="figure-eight normal MED")
    if failed.any():
        y = med[ok].max() if ok.any() else 1.0
        ax1.plot(frames[failed], np.full(failed.sum(), y), "kx", ms=4, label="failed (MED inf)")
    ax1.axhline(0.05, color="0.5", ls="--", lw=0.8, label="0.05 m")
    ax1.set_xlabel("training frames [M]")
    ax1.set_ylabel("MED [m]")
    ax1.grid(alpha=0.3, which="both")
    ax1.legend(loc="upper right", fontsize=8)
    fig.tight_layout()
    out = Path(out)
    fig.savefig(out, dpi=110)
    plt.close(fig)
    return out


def eval_table_markdown(results: dict[str, list[CaseResult]]) -> str:
    """A markdown table: per controller a row of x-y MED, of 3-D MED (mean (std)) and of mean altitude error,
    one column per benchmark case, m."""
    first = next(iter(results.values()))
    lines = ["| controller | error | " + " | ".join(r.case.label for r in first) + " |",
             "|---|---|" + "---|" * len(first)]
    for name, res in results.items():
        for i, (label, cells) in enumerate(error_rows(res)):
            lines.append(f"| {name if i == 0 else ''} | {label} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def write_readme(out_dir: str | Path, name: str, command: str, vehicle_name: str, frames: int, iterations: int,
                 wall_time: float, results: dict[str, list[CaseResult]] | None, config_lines: list[str],
                 init: dict | None = None) -> Path:
    """The bundle's README.md: how it was made, how long it took, how it flies (``init``: the policy a
    fine-tuning run started from, as the trainer records it)."""
    d = Path(out_dir)
    hours, rem = divmod(int(round(wall_time)), 3600)
    origin = "trained from scratch" if init is None else f"fine-tuned from `{init['policy']}`"
    text = [f"# {name}", "",
            f"A SimpleFlight-recipe PPO policy {origin} with `sfdeploy train` for the vehicle "
            f"`{vehicle_name}`.", "", "Produced by:", "", "```bash", command, "```", "",
            f"- training: {iterations} PPO iterations, {frames / 1e6:.1f} M frames, wall time "
            f"{hours} h {rem // 60:02d} min {rem % 60:02d} s (training, checkpoints and periodic evaluation; "
            f"{frames / max(wall_time, 1e-9):,.0f} frames/s)",
            f"- `{CURVE_NAME}`: mean reward, episode length and figure-eight normal MED against training frames",
            "- `metrics.csv`: one row per PPO iteration", 
            "- `policy.ts`, `metadata.json`, `checkpoint.pt`: the bundle (`sfdeploy fly --policy` this directory); "
            "`checkpoint.pt` also holds the optimiser and value-normaliser state for `--resume`", ""]
    if config_lines:
        text += ["Configuration (differences from the recipe defaults):", ""] + [f"- `{c}`" for c in config_lines] + [""]
    if results:
        text += ["`sfdeploy eval` (simulator, MED x-y and 3-D in m, mean (std); z mean = mean of z - z_ref):", "", eval_table_markdown(results), ""]
    p = d / "README.md"
    p.write_text("\n".join(text))
    return p


def config_differences(cfg_dict: dict, default_dict: dict, prefix: str = "") -> list[str]:
    """``key: value`` for every config value that differs from the default."""
    out = []
    for k, v in cfg_dict.items():
        dv = default_dict.get(k)
        if isinstance(v, dict) and isinstance(dv, dict) and k not in ("dr", "effects", "trajectories"):
            out += config_differences(v, dv, f"{prefix}{k}.")
        elif v != dv and not (isinstance(v, float) and isinstance(dv, float) and math.isclose(v, dv)):
            out.append(f"{prefix}{k}: {v}")
    return out
