"""The vehicle's physics core (sfdeploy.vehicle.rotors, .motor_response) and the conversions it uses."""

import math

import numpy as np
import pytest
import torch

from sfdeploy.errors import InputError
from sfdeploy.frames import quat_angle, quat_from_euler
from sfdeploy.logs.usd import CRAZYFLIE_MOTOR_ANGLES_DEG, CRAZYFLIE_MOTOR_DIRECTIONS
from sfdeploy.units import milliseconds_to_seconds, seconds_to_milliseconds, wrap_degrees
from sfdeploy.vehicle.motor_response import lag_factor, lag_response, lag_step, steady_rotor_speed
from sfdeploy.vehicle.rotors import (
    MATCH_TOLERANCE_DEG, RotorGeometry, RotorWrench, inverse_order, match_rotor_order, rotor_thrust,
)
from sfdeploy.vehicle.thrust_map import ThrustMap

X_LAYOUT = RotorGeometry(angles_deg=(45.0, 135.0, 225.0, 315.0), directions=(-1, 1, -1, 1), arm_length=0.1,
                         k_m=1e-3)


def test_wrench_of_an_x_quadrotor_against_a_hand_computed_case():
    # rotor hubs at (+-c, +-c), c = 0.1 / sqrt(2); thrusts 1, 2, 4, 8 N; omega^2 10, 20, 30, 40
    c = 0.1 / math.sqrt(2.0)
    thrust = torch.tensor([[1.0], [2.0], [4.0], [8.0]], dtype=torch.float64)
    omega2 = torch.tensor([[10.0], [20.0], [30.0], [40.0]], dtype=torch.float64)
    torque, force = RotorWrench(X_LAYOUT)(thrust, omega2)
    # roll: sum y_i f_i = c (1 + 2 - 4 - 8); pitch: -sum x_i f_i = -c (1 - 2 - 4 + 8); yaw: -k_m sum dir_i omega_i^2
    assert torque[:, 0].tolist() == pytest.approx([-9 * c, -3 * c, -1e-3 * (-10 + 20 - 30 + 40)], abs=1e-12)
    assert force[:, 0].tolist() == pytest.approx([0.0, 0.0, 15.0], abs=1e-12)


def test_wrench_is_batched_and_matches_thrust_from_rotor_speed():
    speeds = torch.rand(4, 5, dtype=torch.float64) * 2000.0
    omega2, thrust = rotor_thrust(speeds, 2e-8)
    torque, force = RotorWrench(X_LAYOUT)(thrust, omega2)
    assert torque.shape == force.shape == (3, 5)
    for b in range(5):  # a batch is its columns, one vehicle each
        t1, f1 = RotorWrench(X_LAYOUT)(thrust[:, b:b + 1], omega2[:, b:b + 1])
        assert torch.allclose(t1[:, 0], torque[:, b]) and torch.allclose(f1[:, 0], force[:, b])
    assert torch.allclose(force[2], 2e-8 * speeds.square().sum(0))


def test_effectiveness_writes_the_drag_moment_per_newton():
    k_f = 2e-8
    e = X_LAYOUT.effectiveness(k_f)
    assert torch.allclose(e[:2], X_LAYOUT.thrust_to_torque()[:2])
    assert e[2].tolist() == pytest.approx([1e-3 / k_f * d for d in (1, -1, 1, -1)])
    assert e[3].tolist() == [1.0, 1.0, 1.0, 1.0]


def test_crazyflie_firmware_motors_are_matched_to_the_rotors():
    order = match_rotor_order(CRAZYFLIE_MOTOR_ANGLES_DEG, X_LAYOUT, CRAZYFLIE_MOTOR_DIRECTIONS)
    assert order == [3, 2, 1, 0]  # vehicle rotor 1 at 45 deg is the firmware's M4
    assert inverse_order(order) == [3, 2, 1, 0]
    assert X_LAYOUT.permuted(order).angles_deg == CRAZYFLIE_MOTOR_ANGLES_DEG
    assert match_rotor_order([-315.0, -225.0, -135.0, -45.0], X_LAYOUT) == [0, 1, 2, 3]  # angles wrap
    assert inverse_order([2, 0, 3, 1]) == [1, 3, 0, 2]


def test_motor_order_within_the_tolerance_matches_outside_it_is_refused():
    near = [a + MATCH_TOLERANCE_DEG - 1.0 for a in (45.0, 135.0, 225.0, 315.0)]
    assert match_rotor_order(near, X_LAYOUT) == [0, 1, 2, 3]
    with pytest.raises(InputError, match=r"jana\.usd: its motors sit at \[0.0, 90.0, 180.0, 270.0\] deg, the "
                                         r"vehicle's rotors at \[45.0, 135.0, 225.0, 315.0\] deg: no one-to-one"):
        match_rotor_order([0.0, 90.0, 180.0, 270.0], X_LAYOUT, what="jana.usd")
    with pytest.raises(InputError, match="no one-to-one match"):
        match_rotor_order([45.0, 45.0, 225.0, 315.0], X_LAYOUT)
    with pytest.raises(InputError, match=r"its motors spin \[1, 1, -1, -1\]"):
        match_rotor_order([45.0, 135.0, 225.0, 315.0], X_LAYOUT, [1, 1, -1, -1])


def test_lag_step_response_rises_as_one_minus_a_power():
    dt, tau = 0.001, 0.025
    a = lag_factor(dt, tau)
    assert a == pytest.approx(0.04) and lag_factor(0.1, 0.025) == 1.0
    assert lag_factor(dt, torch.tensor([0.025, 0.0005])).tolist() == pytest.approx([0.04, 1.0])
    step = torch.cat((torch.zeros(1, 1), torch.ones(200, 1))).double()
    y = lag_response(step, a)[:, 0]
    k = torch.arange(201, dtype=torch.float64)
    assert torch.allclose(y, 1.0 - (1.0 - a) ** k, atol=1e-12)
    assert float(y[25]) == pytest.approx(1.0 - math.exp(-1.0), abs=0.01)  # 63 % after one time constant


def test_lag_response_is_the_lag_step_recursion():
    target = torch.rand(300, 4, dtype=torch.float64) * 1000.0
    for up, down in ((0.04, None), (0.04, 0.02)):
        rows = [target[0]]
        for k in range(1, len(target)):
            rows.append(lag_step(rows[-1], target[k], up, down))
        assert torch.allclose(lag_response(target, up, down), torch.stack(rows), rtol=1e-12, atol=1e-9)
    # with a slower spin-down the rotor lags further behind a falling target
    fall = torch.cat((torch.ones(1, 1), torch.zeros(50, 1))).double()
    assert float(lag_response(fall, 0.04, 0.02)[-1, 0]) > float(lag_response(fall, 0.04)[-1, 0])


def test_steady_rotor_speed_inverts_the_thrust():
    tm = ThrustMap("quadratic_pwm", (0.0, 0.1, 0.05))
    speed = steady_rotor_speed(tm, torch.tensor([0.5], dtype=torch.float64), 4.0, 1.0 / 2e-8)
    assert float(2e-8 * speed.square()) == pytest.approx(0.1 * 0.5 + 0.05 * 0.25)


def test_conversions_both_ways():
    assert wrap_degrees(350.0) == -10.0 and wrap_degrees(-190.0) == 170.0 and wrap_degrees(45.0) == 45.0
    assert wrap_degrees(wrap_degrees(725.0) + 360.0) == pytest.approx(5.0)
    assert seconds_to_milliseconds(0.025) == pytest.approx(25.0)
    assert milliseconds_to_seconds(seconds_to_milliseconds(0.0123)) == pytest.approx(0.0123)
    q = quat_from_euler(torch.tensor([0.3]), torch.tensor([0.0]), torch.tensor([0.0]))
    assert float(quat_angle(q)) == pytest.approx(0.3)
    assert float(quat_angle(-q)) == pytest.approx(0.3)  # q and -q are one rotation


def test_crazyflie_firmware_order_refuses_a_vehicle_whose_rotors_sit_elsewhere():
    from sfdeploy.crazyflie.motors import firmware_to_vehicle_rotors
    from sfdeploy.paths import CALIBRATION_DIR
    from sfdeploy.vehicle import load_vehicle

    vehicle = load_vehicle(CALIBRATION_DIR / "cf21_imrclab.yaml")
    assert firmware_to_vehicle_rotors(vehicle) == [3, 2, 1, 0]  # M1 front-right is the rotor at 315 deg
    plus = vehicle.with_changes(rotor_angles_deg=(0.0, 90.0, 180.0, 270.0))
    with pytest.raises(InputError, match=r"firmware's motors M1\.\.M4 .*no one-to-one match"):
        firmware_to_vehicle_rotors(plus)  # no silent identity order
    mirrored = vehicle.with_changes(rotor_directions=(1, -1, 1, -1))
    with pytest.raises(InputError, match="spin"):
        firmware_to_vehicle_rotors(mirrored)


def test_a_failed_speed_sensor_is_found_and_replaced_by_its_command():
    from sfdeploy.vehicle.rotor_repair import failed_sensors, repair_rotor_speeds

    rng = np.random.default_rng(0)
    u = 0.4 + 0.2 * rng.random((400, 4))  # commands
    truth = 300.0 + 2000.0 * u + 500.0 * u**2  # rad/s
    speed = truth.copy()
    speed[:, 2] = 0.0  # a dead sensor
    speed[::40, 0] *= 0.5  # another drops out on 2.5 % of the samples: plausible enough
    running = np.ones(400, dtype=bool)
    failed = failed_sensors(speed, running)
    assert failed.rotors == [2] and failed.low_share[2] == 1.0 and failed.healthy == [0, 1, 3]
    labels = ["m1", "m2", "m3", "m4"]
    repaired, rms = repair_rotor_speeds(speed, u, running, failed, "log", labels)
    assert np.allclose(repaired[:, 2], truth[:, 2], rtol=0.02) and np.array_equal(repaired[:, 1], truth[:, 1])
    assert rms < 0.05 * truth.mean()  # the fit sees the plausible drop-outs of rotor 1
    with pytest.raises(InputError, match="log: the speed sensors of m3 read implausibly low.*no motor commands"):
        repair_rotor_speeds(speed, None, running, failed, "log", labels)
    speed[:, 0] = 0.0  # two dead sensors: the other two still make the map
    two = failed_sensors(speed, running)
    assert two.rotors == [0, 2]
    assert np.allclose(repair_rotor_speeds(speed, u, running, two, "log", labels)[0], truth, rtol=0.02)


def test_euler_equation_by_hand_and_both_ways_in_every_layout():
    from sfdeploy.vehicle.rigid_body import angular_acceleration, euler_torque

    J = torch.diag(torch.tensor([1.0, 2.0, 3.0], dtype=torch.float64))
    w = torch.tensor([[1.0, 0.0, 1.0]], dtype=torch.float64)
    # at rest in w_dot, the gyroscopic torque w x J w = (0, Jx - Jz, 0)
    assert euler_torque(w, torch.zeros_like(w), J).tolist() == [[0.0, -2.0, 0.0]]
    g = torch.Generator().manual_seed(0)
    w = torch.randn(5, 3, generator=g, dtype=torch.float64)
    w_dot = torch.randn(5, 3, generator=g, dtype=torch.float64)
    full = J + 0.1 * torch.ones(3, 3, dtype=torch.float64)
    torque = euler_torque(w, w_dot, full)
    assert torch.allclose(angular_acceleration(torque, w, full, torch.linalg.inv(full)), w_dot)
    per_env = full.expand(5, 3, 3)  # one matrix per batch element, component-major vectors
    back = angular_acceleration(torque.T, w.T, per_env, torch.linalg.inv(per_env), dim=0)
    assert torch.allclose(back.T, w_dot) and torch.allclose(euler_torque(w.T, w_dot.T, per_env, dim=0).T, torque)
    diag = torch.tensor([1.0, 2.0, 3.0], dtype=torch.float64)
    assert torch.allclose(angular_acceleration(euler_torque(w, w_dot, J), w, diag), w_dot)
    assert torch.allclose(angular_acceleration(euler_torque(w, w_dot, J).T, w.T, diag[:, None], dim=0).T, w_dot)


def test_semi_implicit_euler_step_by_hand():
    from sfdeploy.vehicle.rigid_body import semi_implicit_euler

    p, v = torch.zeros(1, 3), torch.tensor([[1.0, 0.0, 0.0]])
    q, w = torch.tensor([[1.0, 0.0, 0.0, 0.0]]), torch.zeros(1, 3)
    accel, w_dot = torch.tensor([[0.0, 0.0, 2.0]]), torch.tensor([[0.0, 0.0, math.pi]])
    p, v, q, w = semi_implicit_euler(p, v, q, w, accel, w_dot, torch.tensor(0.5))
    assert v.tolist() == [[1.0, 0.0, 1.0]] and p.tolist() == [[0.5, 0.0, 0.5]]  # position with the new velocity
    assert w[0, 2].item() == pytest.approx(math.pi / 2)
    assert float(quat_angle(q)) == pytest.approx(math.pi / 4) and q[0, 3].item() > 0  # yawed by w h, left
