"""Motor dynamics from step or chirp data: time constant(s) and a pure delay.

Data: the motor command c(t) (fraction, PWM / 65536), the measured rotor speed
omega(t) (rad/s, mean over the rotors logged) and, where logged, the battery voltage,
on one clock. Model (output error):

    d omega / dt = (omega_ss(x(t - d)) - omega) / tau,
    omega_ss(x) = sqrt(max(s0 + s1 x + s2 x^2 + s3 x^3, 0)),   x = vbat c (or c without vbat)

(thrust, ~omega^2, cubic in the motor voltage), with tau = tau_up while the rotor speeds up
and tau_down while it slows down. The model is integrated exactly between samples with
the command held (zero-order hold; a delay that is not a whole number of samples mixes
the two neighbouring commands), and fitted by nonlinear least squares. The single-tau
model is fitted first; the two-constant model is kept only where both directions are
exercised and the constants differ by more than 3 standard errors.

The constants are continuous-time. The simulator's motor lag of ``dt / tau`` per
rate-controller tick is the discrete version: its continuous equivalent is
``-dt / ln(1 - dt / tau)``, within 2 % of tau when tau > 25 dt.
"""

from __future__ import annotations

import math

import numpy as np

from ..errors import InputError
from ..logs.thrust_stand import ThrustStandData
from .fit import Fit, effective_sample_ratio, nonlinear_fit
from .thrust import steady_mask
from .report import FitReport, FitValue

MAX_DELAY_S = 0.2
DELAY_STARTS_S = (0.0, 0.03, 0.08)


def _zoh_mix(c: np.ndarray, j: np.ndarray, frac: np.ndarray) -> np.ndarray:
    """The held command seen over an interval whose delayed start lies ``frac`` of a sample after
    sample ``j``: c[j] for the first (1 - frac) of it, c[j + 1] for the rest."""
    nxt = np.minimum(j + 1, len(c) - 1)
    return (1 - frac) * c[j] + frac * c[nxt]


def simulate_lag(t: np.ndarray, u_ss: np.ndarray, omega0: float, tau_up: float, tau_down: float) -> np.ndarray:
    """First-order lag response at the sample times; ``u_ss[k]`` is the steady-state speed the motor
    heads for over interval k (len(t) - 1 values)."""
    dt = np.diff(t).tolist()
    out = [omega0]
    w = omega0
    for k, target in enumerate(u_ss.tolist()):
        tau = tau_up if target >= w else tau_down
        a = math.exp(-dt[k] / tau)
        w = target + (w - target) * a
        out.append(w)
    return np.asarray(out)


STEADY_DEGREE = 3


def _steady_speed(x: np.ndarray, s: np.ndarray) -> np.ndarray:
    return np.sqrt(np.clip(np.polynomial.polynomial.polyval(x, s), 0.0, None))


def _powers(x: np.ndarray) -> np.ndarray:
    return np.stack([x**k for k in range(STEADY_DEGREE + 1)], axis=-1)


class MotorModel:
    """The lag model on one data set: parameters [log tau_up, (log tau_down,) delay, s0..s3 / scale^2]."""

    def __init__(self, t: np.ndarray, c: np.ndarray, vbat: np.ndarray | None, omega: np.ndarray):
        self.t, self.c, self.omega = t, c, omega
        self.vbat = None if vbat is None else vbat[:-1]  # the voltage acts now; only the command is delayed
        self.scale = float(np.max(np.abs(omega)))

    def inputs(self, delay: float) -> np.ndarray:
        """x = vbat c (or c) over every sample interval, with the command delayed by ``delay`` s."""
        cd = _zoh_mix(self.c, *_delay_index(self.t, delay))
        return cd if self.vbat is None else cd * self.vbat

    def response(self, tau_up: float, tau_down: float, delay: float, s_si: np.ndarray) -> np.ndarray:
        """Modelled rotor speed (rad/s) at the sample times."""
        return simulate_lag(self.t, _steady_speed(self.inputs(delay), s_si), float(self.omega[0]), tau_up, tau_down)

    def unpack(self, x: np.ndarray, two_tau: bool) -> tuple[float, float, float, np.ndarray]:
        tau_up = math.exp(x[0])
        tau_down = math.exp(x[1]) if two_tau else tau_up
        return tau_up, tau_down, float(x[2 if two_tau else 1]), x[-(STEADY_DEGREE + 1):] * self.scale**2

    def residual(self, x: np.ndarray, two_tau: bool) -> np.ndarray:
        return (self.response(*self.unpack(x, two_tau)) - self.omega) / self.scale


def _delay_index(t: np.ndarray, delay: float) -> tuple[np.ndarray, np.ndarray]:
    pos = np.interp(t[:-1] - delay, t, np.arange(len(t)), left=0.0)
    j = np.floor(pos).astype(int)
    return j, pos - j


def fit_motor(t: np.ndarray, c: np.ndarray, omega: np.ndarray, vbat: np.ndarray | None = None, source: str = "",
              tau_guess: float = 0.05) -> FitReport:
    """Fit the motor model to command ``c`` (fraction), rotor speed ``omega`` (rad/s) and battery voltage
    ``vbat`` (V, optional) at times ``t`` (s)."""
    order = np.argsort(t, kind="stable")
    t, c, omega = (np.asarray(x, dtype=np.float64)[order] for x in (t, c, omega))
    vbat = None if vbat is None else np.asarray(vbat, dtype=np.float64)[order]
    if len(t) < 20:
        raise InputError(f"motor data {source}: {len(t)} samples; need at least 20")
    if np.ptp(c) < 1e-3:
        raise InputError(f"motor data {source}: the command never changes; record a step or a chirp")
    if np.any(np.diff(t) <= 0):
        raise InputError(f"motor data {source}: repeated time stamps")
    model = MotorModel(t, c, vbat, omega)
    # steady-state map guess: omega^2 ~ polynomial(x) on the settled samples
    x_now = c if vbat is None else c * vbat
    settled = steady_mask(t, c, 5 * tau_guess)
    settled = settled if settled.sum() > 2 * (STEADY_DEGREE + 1) else np.ones_like(settled)
    s_guess = np.linalg.lstsq(_powers(x_now[settled]), omega[settled] ** 2, rcond=None)[0] / model.scale**2
    dt = float(np.median(np.diff(t)))
    lo = [math.log(dt / 5), 0.0] + [-np.inf] * (STEADY_DEGREE + 1)
    hi = [math.log(5.0), MAX_DELAY_S] + [np.inf] * (STEADY_DEGREE + 1)
    single: Fit | None = None
    for d0 in DELAY_STARTS_S:
        x0 = np.concatenate(([math.log(tau_guess), d0], s_guess))
        f = nonlinear_fit(lambda x: model.residual(x, False), x0, bounds=(lo, hi), x_scale=1.0, what="motor lag")
        if single is None or f.rms < single.rms:
            single = f
    rep = FitReport(title=f"calibrate motor — {source}", source=source, method="motor step/chirp: first-order lag")
    rep.counts["samples"] = len(t)
    tau, _, delay, s_si = model.unpack(single.params, False)
    std = single.std / math.sqrt(effective_sample_ratio(single.residuals))
    tau_std, delay_std = tau * std[0], float(std[1])

    # two constants where both directions are exercised
    gap = _steady_speed(model.inputs(delay), s_si) - omega[:-1]
    big = 0.05 * np.ptp(omega)
    n_up, n_down = int((gap > big).sum()), int((gap < -big).sum())
    rep.counts["spin-up samples"] = n_up
    rep.counts["spin-down samples"] = n_down
    distinct = False
    if min(n_up, n_down) >= 10:
        x0 = np.concatenate(([single.params[0]], single.params))
        two = nonlinear_fit(lambda x: model.residual(x, True), x0, bounds=([lo[0]] + lo, [hi[0]] + hi),
                            x_scale=1.0, what="motor lag (spin-up/down)")
        tu, td, delay2, s2 = model.unpack(two.params, True)
        std2 = two.std / math.sqrt(effective_sample_ratio(two.residuals))
        su, sd = tu * std2[0], td * std2[1]
        distinct = abs(tu - td) > 3.0 * math.hypot(su, sd)
    scale = model.scale
    if distinct:
        how = "first-order lag, separate spin-up/spin-down"
        rep.add(FitValue("motor time constant (spin-up)", tu, su, "s", two.rms * scale, "rad/s", method=how,
                         field="motor_time_constant"))
        rep.add(FitValue("motor time constant (spin-down)", td, sd, "s", two.rms * scale, "rad/s", method=how,
                         field="motor_time_constant_down"))
        rep.add(FitValue("motor time constant (one for both)", tau, tau_std, "s", single.rms * scale, "rad/s",
                         method="first-order lag", note="worse fit than separate constants"))
        delay, delay_std, rms, s_si, tau_up, tau_down = delay2, float(std2[2]), two.rms * scale, s2, tu, td
    else:
        why = ("spin-up and spin-down constants are not distinguishable" if min(n_up, n_down) >= 10 else
               f"too few spin-up/spin-down samples to separate them ({n_up} up, {n_down} down)")
        rep.add(FitValue("motor time constant", tau, tau_std, "s", single.rms * scale, "rad/s",
                         method="first-order lag", note=why, field="motor_time_constant"))
        rms, tau_up, tau_down = single.rms * scale, tau, tau
    detectable = delay > max(2.0 * delay_std, 0.25 * dt)
    rep.add(FitValue("motor delay", delay, delay_std, "s", rms, "rad/s", method="pure delay of the command",
                     note="" if detectable else "no delay detectable"))
    rep.data.update(t=t, c=c, omega=omega, model=model.response(tau_up, tau_down, delay, s_si))
    return rep


def fit_motor_stand(data: ThrustStandData, tau_guess: float = 0.05) -> FitReport:
    """:func:`fit_motor` on a stand file with time, pwm and rpm columns (vbat used where present)."""
    if data.time is None or data.rotor_speed is None or data.command is None:
        raise InputError(f"motor data {data.path}: needs time, pwm and rpm columns")
    return fit_motor(data.time, data.command, data.rotor_speed.mean(axis=1), data.vbat, source=str(data.path),
                     tau_guess=tau_guess)
