"""PX4's rate controller, allocator and thrust curve in the simulator (kind px4_rate)."""

import math

import pytest
import torch

from sfdeploy.paths import CALIBRATION_DIR
from sfdeploy.sim import Simulator
from sfdeploy.sim.rate_control import Px4RateController, make_rate_controller, px4_allocation_matrix
from sfdeploy.vehicle import load_vehicle
from sfdeploy.vehicle.thrust_map import px4_thrust_curve

H = math.sqrt(0.5)


@pytest.fixture(scope="module")
def air():
    return load_vehicle(CALIBRATION_DIR / "air.yaml")


def test_allocation_is_pxs_normalised_quad_x(air):
    roll_pitch, yaw, thrust = px4_allocation_matrix(air)
    # motors: 1 front right CCW, 2 rear left CCW, 3 front left CW, 4 rear right CW (FLU torques)
    assert torch.allclose(roll_pitch[0], torch.tensor([-H, H, H, -H], dtype=torch.float64))  # roll: raise the right
    assert torch.allclose(roll_pitch[1], torch.tensor([-H, H, -H, H], dtype=torch.float64))  # pitch +y: nose down
    assert torch.allclose(yaw, torch.tensor([-1.0, -1.0, 1.0, 1.0], dtype=torch.float64))
    assert torch.allclose(thrust, torch.ones(4, dtype=torch.float64))
    assert isinstance(make_rate_controller(air, torch.device("cpu"), torch.float32), Px4RateController)


@pytest.mark.parametrize("rate_hz", [400.0, 100.0])
def test_hover_holds_and_rate_steps_settle(air, rate_hz):
    sim = Simulator(air, 3, rate_hz=rate_hz)
    hover = torch.full((3,), air.hover_command())
    for _ in range(100):
        s = sim.step(hover, torch.zeros(3, 3))
    assert torch.allclose(s.p, torch.tensor([0.0, 0.0, 1.0]).expand(3, 3), atol=1e-4)
    sim.reset()
    sp = torch.eye(3) * 2.0  # 2 rad/s about x, y and z in the three envs
    rates = []
    for _ in range(40):
        rates.append(sim.step(hover, sp).w.clone())
    rates = torch.stack(rates)
    assert torch.allclose(rates[-10:].diagonal(dim1=1, dim2=2), torch.full((10, 3), 2.0), atol=0.08)
    assert float(rates[..., 0, 0].max()) < 2.3 and float(rates[..., 2, 2].max()) < 2.7  # overshoot of PX4 defaults
    off = ~torch.eye(3, dtype=torch.bool)
    assert float(rates[:, off].abs().max()) < 1e-3  # no cross-coupling


def test_desaturation_keeps_outputs_in_range_and_no_torque_at_zero_thrust(air):
    c = Px4RateController(air, torch.device("cpu"), torch.float32)
    st = c.initial_state(4, torch.device("cpu"), torch.float32)
    thrust_cmd = torch.tensor([0.0, 0.3, 0.95, 0.3])
    rate_sp = torch.tensor([[20.0, 0.0, 0.0], [0.0, 0.0, 0.0], [0.0, -20.0, 20.0], [0.0, 0.0, 50.0]])
    motors, _ = c(st, thrust_cmd, rate_sp, torch.zeros(4, 3), 0.0025)
    assert bool(((motors >= 0) & (motors <= 1)).all())
    assert torch.allclose(motors[0], torch.zeros(4), atol=1e-6)  # airmode off: no torque without thrust
    assert torch.allclose(motors[1], torch.full((4,), 0.3), atol=1e-6)  # t passes through the curve unchanged
    # at high thrust PX4 gives up thrust to keep the roll/pitch/yaw authority
    rel = px4_thrust_curve(motors[2], c.thr_mdl_fac)
    assert float(rel.mean()) < float(px4_thrust_curve(torch.tensor(0.95), c.thr_mdl_fac))
    assert float(rel.max() - rel.min()) > 0.5


def test_reset_and_integral(air):
    c = Px4RateController(air, torch.device("cpu"), torch.float32)
    st = c.initial_state(2, torch.device("cpu"), torch.float32)
    for _ in range(50):
        _, st = c(st, torch.full((2,), 0.3), torch.tensor([[1.0, 0.0, 0.0]] * 2), torch.zeros(2, 3), 0.0025)
    assert float(st[0][0, 0]) == pytest.approx(0.2 * 1.0 * 50 * 0.0025 * (1 - (1 / math.radians(400)) ** 2), rel=0.05)
    c.zero_integral(st, torch.tensor([0]))
    assert float(st[0][0].abs().max()) == 0.0 and float(st[0][1, 0]) > 0
    c.reset_state(st, slice(None), torch.tensor([[0.5, 0.0, 0.0]] * 2))
    assert float(st[0].abs().max()) == 0.0 and torch.allclose(st[1][:, 0], torch.tensor([0.5, 0.5]))
    assert float(st[2].abs().max()) == 0.0
