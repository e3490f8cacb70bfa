"""The px4_curve thrust map, the Air model file and the N <-> PX4 normalised thrust mapping."""

import copy

import pytest
import torch
import yaml

from sfdeploy.errors import InputError
from sfdeploy.paths import CALIBRATION_DIR
from sfdeploy.px4.thrust import Px4Thrust, px4_thrust_for
from sfdeploy.vehicle import ThrustMap, load_vehicle
from sfdeploy.vehicle.commands import collective_thrust_to_command
from sfdeploy.vehicle.model import vehicle_from_dict
from sfdeploy.vehicle.thrust_map import px4_thrust_curve, px4_thrust_curve_inverse

AIR = CALIBRATION_DIR / "air.yaml"
V = 15.2  # the Air's nominal battery voltage


@pytest.fixture(scope="module")
def air():
    return load_vehicle(AIR)


def test_air_model_values_and_provenance(air):
    assert air.mass == 1.2 and air.arm_length == 0.125 and air.rate_controller.kind == "px4_rate"
    assert air.rate_controller.rate_hz == 400.0 and air.rate_controller.kp == (0.15, 0.15, 0.2)
    # Fast-Drone-250 thrust model: 76.2 N at 15.2 V, and hover at u = 0.30 (its hover_percentage)
    assert air.max_collective_thrust() == pytest.approx(0.7583 * 15.2**1.6942, rel=1e-4)
    assert air.hover_command() == pytest.approx(0.30, abs=0.01)
    for name in ("mass", "inertia", "k_f", "k_m", "motor_time_constant", "thrust_map", "rate_controller"):
        assert name in air.provenance
    assert air.provenance["inertia"]["method"] == "estimate"


def test_px4_curve_inverse_and_voltage_law():
    tm = ThrustMap("px4_curve", (0.189575, 1.6942, 0.6786))
    c = torch.linspace(0.0, 1.0, 21, dtype=torch.float64)
    for v in (13.5, 15.2, 16.8):
        assert torch.allclose(tm.command(tm.thrust(c, v), v), c, atol=1e-9)
    assert tm.depends_on_voltage
    full = tm.thrust(torch.tensor(1.0, dtype=torch.float64), 15.2) / tm.thrust(torch.tensor(1.0, dtype=torch.float64), 14.0)
    assert float(full) == pytest.approx((15.2 / 14.0) ** 1.6942)
    # half output gives F/4 + (1 - F)/2 of full thrust
    assert float(px4_thrust_curve(torch.tensor(0.5), 0.6786)) == pytest.approx(0.6786 / 4 + (1 - 0.6786) / 2)
    assert torch.allclose(px4_thrust_curve_inverse(px4_thrust_curve(c, 0.3), 0.3), c, atol=1e-9)
    assert torch.equal(px4_thrust_curve_inverse(c, 0.0), c)


@pytest.mark.parametrize("coeffs", [[1.0, 0.0, 1.5], [1.0, -1.0, 0.5], [1.0, 0.5]])
def test_px4_curve_validation_names_the_field(coeffs):
    d = copy.deepcopy(yaml.safe_load(AIR.read_text()))
    d["thrust_map"]["coeffs"] = coeffs
    with pytest.raises(InputError, match=r"^thrust_map\.coeffs"):
        vehicle_from_dict(d)


def test_mapping_is_linear_when_thr_mdl_fac_matches(air):
    m = px4_thrust_for(air)
    assert m.thr_mdl_fac == 0.6786
    T = torch.tensor([0.0, 5.0, 11.772, 40.0, 76.229], dtype=torch.float64)
    assert torch.allclose(m.to_normalized(T, V), T / 76.229, atol=1e-5)
    assert m.hover_thrust() == pytest.approx(11.772 / 76.229, abs=1e-5)
    assert m.px4_params()["MPC_THR_HOVER"] == pytest.approx(0.1544, abs=1e-4)
    assert torch.allclose(m.to_newtons(m.to_normalized(T, V), V), T, atol=1e-6)
    # beyond full thrust it saturates at 1
    assert float(m.to_normalized(torch.tensor(100.0), V)) == pytest.approx(1.0, abs=1e-12)


def test_mapping_compensates_the_battery_and_follows_another_thr_mdl_fac(air):
    m = px4_thrust_for(air)
    weight = torch.tensor(air.weight)
    # a sagging battery needs more normalised thrust for the same N: (15.2 / 14.0)^1.6942 more
    assert float(m.to_normalized(weight, 14.0) / m.to_normalized(weight, V)) == pytest.approx((15.2 / 14.0) ** 1.6942)
    # PX4 left at THR_MDL_FAC 0 while the motors are quadratic-ish: t is then the motor output itself
    m0 = px4_thrust_for(air, thr_mdl_fac=0.0)
    u_hover = collective_thrust_to_command(weight, air, 15.2)
    assert float(m0.to_normalized(weight, V)) == pytest.approx(float(u_hover), abs=1e-6)
    assert float(m0.to_newtons(m0.to_normalized(weight, V), V)) == pytest.approx(air.weight, rel=1e-6)


def test_mapping_round_trips_through_its_file_form(air):
    m = px4_thrust_for(air)
    again = Px4Thrust.from_dict(yaml.safe_load(yaml.safe_dump(m.to_dict())))
    assert again == m
    with pytest.raises(InputError, match="thr_mdl_fac"):
        Px4Thrust.from_dict({**m.to_dict(), "thr_mdl_fac": 2.0})
    with pytest.raises(InputError, match="missing or malformed"):
        Px4Thrust.from_dict({"n_motors": 4})


def test_the_linear_mapping_is_one_division_and_the_two_step_mapping_agrees_with_it(air):
    """With THR_MDL_FAC = the motors' factor, t = T / T_max directly; through the motor output and PX4's curve
    (what a THR_MDL_FAC 1e-9 away does) the same numbers come out."""
    m = px4_thrust_for(air)
    near = px4_thrust_for(air, thr_mdl_fac=m.thr_mdl_fac + 1e-9)
    assert m.linear and not near.linear
    T = torch.linspace(0.0, 90.0, 19, dtype=torch.float64)
    for v in (13.5, 15.2, 16.5):
        assert torch.allclose(m.to_normalized(T, v), near.to_normalized(T, v), atol=1e-8)
        assert torch.allclose(m.to_newtons(m.to_normalized(T, v), v), T.clamp(max=m.max_thrust(v)), atol=1e-9)
