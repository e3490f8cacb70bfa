"""Rotor-speed repair: the one home of replacing a failed rotor-speed sensor by what its motor command gives.

A logged rotor speed (rad/s) is implausible where it reads below ``LOW_FRACTION`` of the median of the four
rotors of that sample (a dead sensor reads zero; a loose one drops out now and then). A sensor implausible on
more than ``FAILED_SHARE`` of the samples where the rotors turn has failed (at most two of four can). Its speed is then taken from its
motor command through the command -> speed map omega = c0 + c1 u + c2 u^2 fitted on the healthy rotors.

What the caller feeds as ``u`` is its own: the model-check replay the commands through the vehicle's motor lag
(it knows the lag), the flight fit the commands shifted by the delay it measured.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from ..errors import InputError

LOW_FRACTION = 0.7
"""A reading below this fraction of the sample's median rotor speed is implausible."""
FAILED_SHARE = 0.1
"""A sensor implausible on more than this share of the running samples has failed."""
MIN_RUNNING = 20
"""Fewer running samples than this say nothing about the sensors."""


@dataclass(frozen=True)
class FailedSensors:
    """Which rotors' speed sensors failed: ``rotors`` (0-based) and, per rotor, the share of running samples
    where it read implausibly low."""

    rotors: list[int]
    low_share: np.ndarray

    @property
    def healthy(self) -> list[int]:
        return [i for i in range(len(self.low_share)) if i not in self.rotors]


def failed_sensors(speed: np.ndarray, running: np.ndarray) -> FailedSensors:
    """The failed speed sensors of ``speed`` (N, 4) rad/s over the samples where ``running`` (N,) is true
    (none when fewer than ``MIN_RUNNING`` samples run)."""
    if np.count_nonzero(running) < MIN_RUNNING:
        return FailedSensors([], np.zeros(speed.shape[1]))
    turning = speed[running]
    ref = np.median(turning, axis=1)
    low = np.mean(turning < LOW_FRACTION * ref[:, None], axis=0)
    return FailedSensors([i for i in range(speed.shape[1]) if low[i] > FAILED_SHARE], low)


def repair_rotor_speeds(speed: np.ndarray, command: np.ndarray | None, running: np.ndarray, failed: FailedSensors,
                        what: str, labels: Sequence[str]) -> tuple[np.ndarray, float]:
    """``speed`` (N, 4) rad/s with the failed rotors' columns replaced by their ``command`` (N, 4, the caller's
    command feed) through the map fitted on the healthy rotors' running samples; and that map's RMS error (rad/s).
    Raises :class:`~sfdeploy.errors.InputError` naming ``what`` and the failed sensors (``labels``, one per
    column) when there is nothing to stand in for them."""
    if not failed.rotors:
        return speed, 0.0
    names = ", ".join(labels[i] for i in failed.rotors)
    if command is None:
        raise InputError(f"{what}: the speed sensors of {names} read implausibly low in flight and there are no "
                         "motor commands to stand in for them")
    healthy = failed.healthy  # at most two of four read below the median: two or more are left
    x = command[running][:, healthy].ravel()
    y = speed[running][:, healthy].ravel()
    coef = np.polyfit(x, y, 2)
    rms = float(np.sqrt(np.mean((np.polyval(coef, x) - y) ** 2)))
    speed = speed.copy()
    for i in failed.rotors:
        speed[:, i] = np.polyval(coef, command[:, i])
    return speed, rms
