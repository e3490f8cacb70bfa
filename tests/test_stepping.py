"""The one stepping core (sfdeploy.sim.stepping): CTBR through the calibration model, the closed loop, the pacer."""

import threading
import time

import pytest
import torch

from sfdeploy.control import GeometricController
from sfdeploy.sim import Simulator
from sfdeploy.sim.stepping import Pacer, Stepper, closed_loop
from sfdeploy.trajectories import make_trajectory
from sfdeploy.types import CTBR


def test_weight_through_the_calibration_model_hovers_and_a_heavier_belief_climbs(vehicle):
    """The command fraction comes from the calibration model: believing the vehicle 20 % heavier (k_f 20 %
    lower) asks for more than the true vehicle's hover command, and the true vehicle climbs."""
    true = Stepper(Simulator(vehicle, 1))
    believed = Stepper(Simulator(vehicle, 1), vehicle.with_changes(k_f=vehicle.k_f * 0.8))
    cmd = CTBR(torch.tensor([vehicle.weight]), torch.zeros(1, 3))
    for _ in range(50):
        s_true, s_believed = true.step(cmd), believed.step(cmd)
    assert float(true.firmware_command(cmd)[0]) == pytest.approx(vehicle.hover_command(), rel=1e-4)
    assert abs(float(s_true.p[0, 2]) - 1.0) < 1e-3 and float(s_true.v[0, 2]) == pytest.approx(0.0, abs=1e-2)
    assert float(s_believed.p[0, 2]) > 1.05


def test_motors_off_falls_and_float64_simulator_takes_float32_commands(vehicle):
    st = Stepper(Simulator(vehicle, 2, dtype=torch.float64))
    thrust, rates = st.firmware_command(CTBR(torch.full((2,), vehicle.weight), torch.zeros(2, 3)))
    assert thrust.dtype == rates.dtype == torch.float64
    for _ in range(20):
        s = st.step_motors_off()
    assert float(st.sim.motor_command.abs().max()) < 1e-6
    assert float(s.v[0, 2]) == pytest.approx(-9.81 * 0.2, rel=0.1)  # free fall for 0.2 s (rotors spin down)


class _Counting(GeometricController):
    """The baseline that counts its calls and gives NaN on call ``nan_at``."""

    def __init__(self, vehicle, nan_at: int = -1):
        super().__init__(vehicle)
        self.calls, self.nan_at = 0, nan_at

    def act(self, state, traj, t):
        cmd = super().act(state, traj, t)
        self.calls += 1
        return CTBR(cmd.thrust * float("nan"), cmd.rates) if self.calls == self.nan_at else cmd


def test_closed_loop_holds_the_command_and_flies_nan_as_zero(vehicle):
    sim = Simulator(vehicle, 1, dt=0.002, rate_hz=500.0)
    traj = make_trajectory("figure8", "normal", laps=1)
    sim.reset(p=traj.start())
    ctrl = _Counting(vehicle, nan_at=3)
    steps = list(closed_loop(Stepper(sim), ctrl, traj, 50, hold=5))
    assert ctrl.calls == 10 and [s.k for s in steps] == list(range(50))
    assert steps[4].command is steps[0].command and steps[5].command is not steps[0].command
    assert not bool(steps[10].command.thrust.isfinite().all())  # the caller sees the NaN it was given...
    assert bool(steps[14].state.p.isfinite().all())  # ...the vehicle flew zero thrust meanwhile
    assert abs(float(steps[-1].state.p[0, 2]) - float(traj.start()[0, 2])) < 0.05  # and then the baseline held it


def test_pacer_keeps_the_period_and_counts_overruns():
    stop = threading.Event()
    pacer = Pacer(0.005, stop)
    t0 = time.perf_counter()
    for _ in range(20):
        pacer.wait()
    assert 0.1 <= time.perf_counter() - t0 < 0.5 and pacer.overruns == 0
    time.sleep(0.02)  # a tick four periods late
    pacer.wait()
    assert pacer.overruns == 1
    stop.set()
    t0 = time.perf_counter()
    for _ in range(20):
        pacer.wait()
    assert time.perf_counter() - t0 < 0.05  # once stopped it no longer sleeps
