"""PNG figures of calibration data against the fitted models."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..plots import _pyplot
from ..units import newtons_to_millinewtons, rad_s_to_rpm
from .report import FitReport
from .thrust import N_MOTORS, per_motor_thrust


def _save(fig, out: Path) -> Path:
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.tight_layout()
    fig.savefig(out, dpi=110)
    _pyplot().close(fig)
    return out


def plot_thrust_stand(rep: FitReport, out: Path) -> Path:
    """Thrust against rotor speed^2 (k_f) and against command (both thrust maps)."""
    plt = _pyplot()
    d = rep.data
    if d.get("thrust") is None:  # a stand without a thrust column: the rotor speed against the command
        fig, ax = plt.subplots(figsize=(6, 4.4))
        ax.plot(d["command"], d["rotor_speed"].mean(axis=1), "o", ms=3, label="measured (mean of the rotors)")
        ax.set_xlabel("command c = pwm / 65536")
        ax.set_ylabel("rotor speed [rad/s]")
        ax.grid(alpha=0.3)
        ax.legend()
        return _save(fig, out)
    fig, axes = plt.subplots(1, 2, figsize=(11, 4.4))
    ax = axes[0]
    if d.get("rotor_speed") is not None:
        w2 = (d["rotor_speed"] ** 2).sum(axis=1) * N_MOTORS / d["rotor_speed"].shape[1]
        ax.plot(w2, newtons_to_millinewtons(d["thrust"]), "o", ms=3, label="measured")
        x = np.linspace(0, w2.max(), 50)
        ax.plot(x, newtons_to_millinewtons(d["k_f"] * x), "k-", lw=1, label=f"k_f = {d['k_f']:.4g}")
        ax.set_xlabel("sum omega_i^2 [(rad/s)^2]")
        ax.legend()
    ax.set_ylabel("total thrust [mN]")
    ax.grid(alpha=0.3)
    ax = axes[1]
    ax.plot(d["command"], newtons_to_millinewtons(d["thrust"]), "o", ms=3, color="0.5", label="measured")
    if len(d["rejected_command"]):
        ax.plot(d["rejected_command"], newtons_to_millinewtons(d["rejected_thrust"]), "x", ms=4, color="C3", label="rejected")
    c = np.linspace(d["command"].min(), d["command"].max(), 100)
    volts = np.percentile(d["vbat"], [5, 50, 95]) if d["vbat"] is not None else [4.0]
    for k, (kind, tm) in enumerate(d["thrust_maps"].items()):
        mark = " (selected)" if kind == d["chosen_map"] else ""
        for j, v in enumerate(volts if tm.depends_on_voltage else volts[1:2]):
            at = f" at {v:.2f} V" if tm.depends_on_voltage else ""
            ax.plot(c, newtons_to_millinewtons(N_MOTORS * per_motor_thrust(tm, c, v)), f"C{k + 1}", ls=("--", "-", ":")[j % 3]
                    if tm.depends_on_voltage else "-", lw=1.2, label=kind + mark + at)
    ax.set_xlabel("command c = pwm / 65536")
    ax.set_ylabel("total thrust [mN]")
    ax.legend()
    ax.grid(alpha=0.3)
    fig.suptitle(rep.title)
    return _save(fig, out)


def plot_motor(rep: FitReport, out: Path) -> Path:
    """Measured against modelled rotor speed over time, with the command."""
    plt = _pyplot()
    d = rep.data
    fig, ax = plt.subplots(figsize=(11, 4.2))
    ax.plot(d["t"], rad_s_to_rpm(d["omega"]), "C0.", ms=2, label="measured")
    ax.plot(d["t"], rad_s_to_rpm(d["model"]), "k-", lw=1, label="first-order lag fit")
    ax.set_xlabel("t [s]")
    ax.set_ylabel("rotor speed [rpm]")
    ax2 = ax.twinx()
    ax2.step(d["t"], d["c"], "C3-", lw=0.8, where="post", alpha=0.6)
    ax2.set_ylabel("command", color="C3")
    ax.legend(loc="upper left")
    ax.grid(alpha=0.3)
    ax.set_title(rep.title)
    return _save(fig, out)


def plot_flight(rep: FitReport, out: Path) -> Path:
    """Vertical specific force (thrust fit) and the three torques (inertia fit), data against model."""
    plt = _pyplot()
    d = rep.data
    fig, axes = plt.subplots(4, 1, figsize=(11, 9), sharex=True)
    lvl = d["level"]
    axes[0].plot(d["t"][lvl], d["measured_acc"][lvl], "C0-", lw=0.8, label="dvz/dt + g")
    axes[0].plot(d["t"][lvl], d["model_acc"][lvl], "k-", lw=0.8, label="(k_f/m) R_zz sum omega^2")
    axes[0].set_ylabel("m/s^2")
    axes[0].legend(loc="upper right")
    for a, axis in enumerate("xyz"):
        ax = axes[a + 1]
        ax.plot(d["tau_t"], newtons_to_millinewtons(d["tau_measured"][:, a]), "C0-", lw=0.8, label="torque from rotor speeds")
        ax.plot(d["tau_t"], newtons_to_millinewtons(d["tau_model"][:, a]), "k-", lw=0.8, label="J w_dot + w x Jw (both high-passed)")
        ax.set_ylabel(f"tau_{axis} [mN m]")
        ax.grid(alpha=0.3)
    axes[1].legend(loc="upper right")
    axes[-1].set_xlabel("t [s]")
    fig.suptitle(rep.title)
    return _save(fig, out)
