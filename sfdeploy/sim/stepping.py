"""The one stepping core: controller -> command -> vehicle step, batched, with an optional real-time pacer.

Everything that flies the :class:`~sfdeploy.sim.Simulator` goes through a :class:`Stepper`: the in-process
link (SimLink), the benchmark (eval), ``simulate-log``, the training environment and both simulated peers
(through :class:`~sfdeploy.sim.realtime.RealtimeVehicle`). A CTBR command (collective thrust N, body rates
rad/s FLU) becomes the firmware command (collective motor-command fraction = PWM / 65536, body-rate setpoint
rad/s FLU) through the thrust map of the *calibration* model (what the pilot believes) at the simulated
battery voltage, and the simulator flies its own (true) vehicle one control period ``sim.dt`` s.

:func:`closed_loop` runs a controller on it (every ``hold`` steps, the command held in between);
:class:`Pacer` paces a loop to the wall clock.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass

import torch

from ..control.base import Controller
from ..trajectories import Trajectory
from ..types import CTBR, State
from ..vehicle import VehicleModel
from ..vehicle.commands import collective_thrust_to_command
from .simulator import Simulator


class Stepper:
    """Steps ``sim`` (a batch of B) with CTBR or firmware commands; ``calibration`` defaults to the flown vehicle."""

    def __init__(self, sim: Simulator, calibration: VehicleModel | None = None):
        self.sim = sim
        self.calibration = calibration or sim.vehicle
        kw = {"device": sim.device, "dtype": sim.dtype}
        self._off = torch.zeros(sim.batch_size, **kw), torch.zeros(sim.batch_size, 3, **kw)

    def firmware_command(self, cmd: CTBR, *, finite: bool = False) -> tuple[torch.Tensor, torch.Tensor]:
        """(collective command fraction (B,), rate setpoint (B, 3) rad/s FLU) in the simulator's dtype for ``cmd``
        at the current battery voltage; ``finite``: non-finite values become 0 first (a crashed controller)."""
        thrust, rates = cmd.thrust, cmd.rates
        if finite:
            thrust, rates = torch.nan_to_num(thrust), torch.nan_to_num(rates)
        dtype = self.sim.dtype
        if thrust.dtype != dtype:  # a float32 controller on a float64 simulator (simulate-log)
            thrust, rates = thrust.to(dtype), rates.to(dtype)
        return collective_thrust_to_command(thrust, self.calibration, self.sim.state.vbat), rates

    def step(self, cmd: CTBR, *, finite: bool = False) -> State:
        """One control period under the CTBR command ``cmd`` (batch B); returns the true state after it."""
        return self.sim.step(*self.firmware_command(cmd, finite=finite))

    def step_firmware(self, thrust: torch.Tensor, rates: torch.Tensor) -> State:
        """One control period under a firmware command: thrust (B,) command fraction, rates (B, 3) rad/s FLU."""
        return self.sim.step(thrust, rates)

    def step_motors_off(self) -> State:
        """One control period with the motors off: zero thrust and rates, the rate controller's integral zeroed.
        The Crazyflie firmware model then commands exactly 0; the PX4 model still mixes its rate output."""
        self.sim.reset_rate_controller()
        return self.sim.step(*self._off)


@dataclass
class LoopStep:
    """One step of :func:`closed_loop`: step index ``k``; the state the controller last saw (``estimate``) and
    the CTBR ``command`` it gave then (held since); the true ``state`` after the step."""

    k: int
    estimate: State
    command: CTBR
    state: State


def closed_loop(stepper: Stepper, controller: Controller, traj: Trajectory, steps: int, *, hold: int = 1,
                estimate: Callable[[], State] | None = None,
                clock: Callable[[int], torch.Tensor] | None = None) -> Iterator[LoopStep]:
    """Fly ``controller`` on ``traj`` for ``steps`` simulator steps, yielding after each.

    The controller acts every ``hold`` steps on ``estimate()`` (default: the simulator's observation) at time
    ``clock(k)`` s (default: the simulator's clock), its command held for ``hold`` steps; non-finite commands
    fly as 0 (the caller sees them in :attr:`LoopStep.command`).
    """
    sim = stepper.sim
    estimate = estimate or sim.observe
    clock = clock or (lambda k: sim.t)
    controller.reset(sim.batch_size)
    est = cmd = firmware = None
    for k in range(steps):
        if k % hold == 0:
            est = estimate()
            cmd = controller.act(est, traj, clock(k))
            firmware = stepper.firmware_command(cmd, finite=True)
        yield LoopStep(k, est, cmd, stepper.step_firmware(*firmware))


class Pacer:
    """Paces a loop to one tick every ``period`` s of wall-clock time; :meth:`wait` returns early once ``stop`` is
    set. A tick that starts more than a period late counts as an overrun and restarts the schedule from now."""

    def __init__(self, period: float, stop: threading.Event):
        self.period = period
        self.stop = stop
        self.overruns = 0
        self._next = time.perf_counter()

    def restart(self) -> None:
        """Count the next tick from now."""
        self._next = time.perf_counter()

    def wait(self) -> None:
        """Sleep until the next tick is due."""
        self._next += self.period
        slack = self._next - time.perf_counter()
        if slack > 0:
            self.stop.wait(slack)
        elif slack < -self.period:
            self.overruns += 1
            self._next = time.perf_counter()
