import math

import pytest
import torch

from sfdeploy.sim import Simulator
from sfdeploy.units import GRAVITY


def hover(sim, n=1):
    c = torch.full((sim.batch_size,), sim.vehicle.hover_command())
    for _ in range(n):
        sim.step(c, torch.zeros(sim.batch_size, 3))
    return sim.state


@pytest.mark.parametrize("rate_hz", [100.0, 500.0])
def test_hover_is_an_equilibrium(vehicle, rate_hz):
    sim = Simulator(vehicle, 3, rate_hz=rate_hz)
    s = hover(sim, 200)
    assert sim.rate_ticks == (1 if rate_hz == 100 else 5)
    assert torch.allclose(s.p, torch.tensor([[0.0, 0.0, 1.0]] * 3), atol=1e-4)
    assert s.v.abs().max() < 1e-4 and s.w.abs().max() < 1e-5


def test_motor_lag_is_simpleflight_factor(vehicle):
    sim = Simulator(vehicle, 1)
    w_h = float(sim.hover_rotor_speed()[0])
    sim.step(torch.ones(1), torch.zeros(1, 3))
    expected = w_h + 0.4 * (vehicle.max_rotor_speed - w_h)  # dt / T_m = 0.01 / 0.025
    assert sim.state.rotor_speed[0].mean().item() == pytest.approx(expected, rel=1e-5)


def test_body_rate_setpoint_is_tracked_in_flu(vehicle):
    sim = Simulator(vehicle, 3)
    sp = torch.eye(3)  # 1 rad/s about x, y, z
    c = torch.full((3,), vehicle.hover_command())
    for _ in range(60):
        sim.step(c, sp)
    w = sim.state.w
    assert torch.allclose(w.diagonal(), torch.ones(3), atol=0.05)
    assert (w - torch.diag(w.diagonal())).abs().max() < 0.05


def test_zero_thrust_switches_the_crazyflie_motors_off(vehicle):
    """The firmware zeroes roll, pitch and yaw when thrust is 0: a spinning, stopped vehicle gets no motor command,
    while the same spin with a little thrust is corrected by the rate PID."""
    sim = Simulator(vehicle, 2)
    sim.reset(p=torch.tensor([[0.0, 0.0, 1.0], [0.0, 0.0, 1.0]]), w=torch.tensor([[3.0, -2.0, 1.0]] * 2))
    sim.step(torch.tensor([0.0, 0.05]), torch.zeros(2, 3))
    assert sim.motor_command[0].abs().max().item() == 0.0
    assert sim.motor_command[1].max().item() - sim.motor_command[1].min().item() > 0.01
    assert sim.controller_state[0][0].abs().max().item() == 0.0  # the integral is reset too


def test_batch_of_one_matches_batch_of_many(vehicle):
    g = torch.Generator().manual_seed(3)
    cmds = [(0.6 + 0.1 * torch.rand(4, generator=g), torch.randn(4, 3, generator=g)) for _ in range(50)]
    big = Simulator(vehicle, 4)
    for c, r in cmds:
        big.step(c, r)
    for i in range(4):
        one = Simulator(vehicle, 1)
        for c, r in cmds:
            one.step(c[i:i + 1], r[i:i + 1])
        assert torch.allclose(one.state.p, big.state.p[i:i + 1], atol=1e-6)
        assert torch.allclose(one.state.q, big.state.q[i:i + 1], atol=1e-6)


def test_per_env_mass_changes_acceleration(vehicle):
    sim = Simulator(vehicle, 2)
    sim.set_params(torch.tensor([1]), mass=torch.tensor([vehicle.mass * 1.25]))
    hover(sim)
    az = sim.specific_force[:, 2]
    assert az[0].item() == pytest.approx(GRAVITY, rel=1e-4)
    assert az[1].item() == pytest.approx(GRAVITY / 1.25, rel=1e-4)


def test_ground_stops_a_falling_vehicle(vehicle):
    sim = Simulator(vehicle, 1)
    sim.reset(p=torch.tensor([[0.0, 0.0, 0.2]]), hover=False)
    for _ in range(100):
        sim.step(torch.zeros(1), torch.zeros(1, 3))
    assert sim.state.p[0, 2].item() == 0.0 and sim.state.v.abs().max().item() == 0.0


def test_state_is_component_major_and_writable_in_place(vehicle):
    sim = Simulator(vehicle, 4)
    hover(sim)
    assert sim.state.p.shape == (4, 3) and sim.state.p.T.is_contiguous()
    sim.state.p[2] = torch.tensor([1.0, 2.0, 3.0])  # an in-place write reaches the simulator
    hover(sim)
    assert torch.allclose(sim.state.p[2], torch.tensor([1.0, 2.0, 3.0]), atol=1e-4)
    sim.state.v = torch.zeros(4, 3) + torch.tensor([1.0, 0.0, 0.0])  # a replaced (row-major) tensor too
    hover(sim)
    assert torch.allclose(sim.state.p[:, 0], torch.tensor([0.01, 0.01, 1.01, 0.01]), atol=1e-4)


def test_compiled_step_matches_eager(vehicle):
    """compile=True runs the same period: wind state, latency queue and set_params must all reach it."""
    effects = {"wind": {"gust_std": 1.0}, "latency": {"delay": 0.02}, "rotor_drag": {}, "battery_sag": {}}
    eager, compiled = (Simulator(vehicle, 2, effects=effects, seed=1, compile=c) for c in (False, True))
    g = torch.Generator().manual_seed(5)
    for k in range(40):
        thrust = 0.55 + 0.1 * torch.rand(2, generator=g)
        rates = torch.randn(2, 3, generator=g)
        if k == 20:
            for sim in (eager, compiled):
                sim.set_params(torch.tensor([1]), mass=torch.tensor([vehicle.mass * 1.2]))
        for sim in (eager, compiled):
            sim.step(thrust, rates)
    for name in ("p", "q", "v", "w", "rotor_speed", "vbat"):
        assert torch.allclose(getattr(eager.state, name), getattr(compiled.state, name), rtol=1e-5, atol=1e-5), name
    assert torch.allclose(eager.specific_force, compiled.specific_force, atol=1e-4)
    assert torch.allclose(eager.motor_command, compiled.motor_command, atol=1e-5)
    assert eager.state.p[1, 2] < eager.state.p[0, 2] - 0.01  # the heavier env sank: set_params took effect
