"""Every physical effect: sign and size of its contribution against a hand calculation.

The registry's checks and the capabilities that replace type checks are at the end.

The simulator is set up in hover (thrust = weight, rotors at the hover speed
w_h = sqrt(m g / (4 k_f))) in a chosen state, stepped once, and the specific
force (body frame, what an accelerometer reads) or the body rates compared with
the formula of the effect.
"""

import math

import pytest
import torch

from sfdeploy.effects import EFFECTS, Effect, EffectInputs, command_delay, force_effects, overlapping, \
    parse_effects_spec, validate_effects
from sfdeploy.errors import InputError
from sfdeploy.modelcheck import CANDIDATES
from sfdeploy.paths import CALIBRATION_DIR
from sfdeploy.sim import Simulator
from sfdeploy.units import GRAVITY
from sfdeploy.vehicle import load_vehicle


def one_step(vehicle, effects, v=(0.0, 0.0, 0.0), z=1.0, rates=(0.0, 0.0, 0.0)):
    sim = Simulator(vehicle, 1, effects=effects)
    sim.reset(p=torch.tensor([[0.0, 0.0, z]]), v=torch.tensor([list(v)]))
    sim.step(torch.tensor([vehicle.hover_command()]), torch.tensor([list(rates)]))
    return sim


@pytest.fixture(scope="module")
def w_h(vehicle):
    return math.sqrt(vehicle.mass * GRAVITY / (4 * vehicle.k_f))


def test_rotor_drag(vehicle, w_h):
    k_d = 2e-6
    sim = one_step(vehicle, {"rotor_drag": {"k_d": k_d}}, v=(1.0, 0.0, 0.0))
    expected = -k_d * 4 * w_h * 1.0 / vehicle.mass  # opposes the velocity
    assert expected < 0
    assert sim.specific_force[0, 0].item() == pytest.approx(expected, rel=1e-3)
    assert sim.specific_force[0, 2].item() == pytest.approx(GRAVITY, rel=1e-4)  # no vertical part


def test_induced_inflow(vehicle, w_h):
    k_z = 7.55e-7
    sim = one_step(vehicle, {"induced_inflow": {"k_z": k_z}}, v=(0.0, 0.0, 1.0))
    loss = k_z * 4 * w_h / vehicle.mass  # thrust lost per m/s of climb, as an acceleration
    assert sim.specific_force[0, 2].item() == pytest.approx(GRAVITY - loss, rel=1e-5)
    assert 0.01 < loss / GRAVITY < 0.04  # 1-4 % of hover thrust per m/s (SYSID.md)


def test_ground_effect(vehicle):
    R = 0.023
    sim = one_step(vehicle, {"ground_effect": {"rotor_radius": R}}, z=0.05)
    factor = 1 / (1 - (R / (4 * 0.05)) ** 2)  # Cheeseman-Bennett: +1.3 % at 5 cm
    assert factor == pytest.approx(1.0134, abs=1e-4)
    assert sim.specific_force[0, 2].item() == pytest.approx(GRAVITY * factor, rel=1e-5)
    far = one_step(vehicle, {"ground_effect": {"rotor_radius": R}}, z=1.0)
    assert far.specific_force[0, 2].item() == pytest.approx(GRAVITY * (1 / (1 - (R / 4) ** 2)), rel=1e-6)


def test_battery_sag(vehicle):
    sim = one_step(vehicle, {"battery_sag": {"v_full": 4.15, "drain": 0.0, "load_drop": 0.3, "v_nominal": 4.0}})
    vbat = 4.15 - 0.3 * 0.625  # hover is 62.5 % of full thrust
    assert sim.state.vbat[0].item() == pytest.approx(vbat, abs=1e-4)
    assert sim.specific_force[0, 2].item() == pytest.approx(GRAVITY * (vbat / 4.0) ** 2, rel=1e-4)
    # 4.1 V -> 3.7 V at a fixed command loses 16-19 % thrust (SYSID.md)
    assert 0.16 < 1 - (3.7 / 4.1) ** 2 < 0.19


def test_motor_asymmetry(vehicle):
    sim = one_step(vehicle, {"motor_asymmetry": {"scale": [1.1, 1.0, 1.0, 1.0]}})
    f_h = vehicle.weight / 4
    arm = vehicle.arm_length * math.sqrt(0.5)  # rotor 1 at 45 deg: x = y = arm / sqrt 2
    wdot = torch.tensor([arm * 0.1 * f_h / 1.4e-5, -arm * 0.1 * f_h / 1.4e-5])  # roll +, pitch -
    assert torch.allclose(sim.state.w[0, :2], wdot * 0.01, rtol=1e-3)
    assert sim.specific_force[0, 2].item() == pytest.approx(GRAVITY * 1.025, rel=1e-4)


def test_thrust_linear_term(vehicle, w_h):
    sim = one_step(vehicle, {"thrust_linear_term": {"k_lin": 1e-5}})
    assert sim.specific_force[0, 2].item() == pytest.approx(GRAVITY + 4e-5 * w_h / vehicle.mass, rel=1e-5)


def test_com_offset(vehicle):
    sim = one_step(vehicle, {"com_offset": {"offset": [0.01, 0.0, 0.0]}})
    # tau = -r x F = -(0.01, 0, 0) x (0, 0, m g) = (0, 0.01 m g, 0): pitches nose down (FLU +y)
    assert sim.state.w[0, 1].item() == pytest.approx(0.01 * vehicle.weight / 1.4e-5 * 0.01, rel=1e-3)
    assert abs(sim.state.w[0, 0].item()) < 1e-6


def test_constant_force_linear_drag_and_wind(vehicle):
    m = vehicle.mass
    sim = one_step(vehicle, {"constant_force": {"force": [0.01, 0.0, 0.0]}})
    assert sim.specific_force[0, 0].item() == pytest.approx(0.01 / m, rel=1e-5)
    sim = one_step(vehicle, {"linear_drag": {"c_xy": 0.02, "c_z": 0.0}}, v=(0.0, 1.0, 0.0))
    assert sim.specific_force[0, 1].item() == pytest.approx(-0.02 / m, rel=1e-5)
    sim = one_step(vehicle, {"wind": {"mean": [2.0, 0.0, 0.0], "gust_std": 0.0, "c_wind": 0.01}})
    assert sim.specific_force[0, 0].item() == pytest.approx(0.02 / m, rel=1e-5)


def test_wind_gusts_have_the_set_spread(vehicle):
    sim = Simulator(vehicle, 4000, effects={"wind": {"gust_std": 0.5, "gust_time": 0.5, "c_wind": 0.01}})
    for _ in range(100):
        sim.step(torch.full((4000,), vehicle.hover_command()), torch.zeros(4000, 3))
    wind = sim.effects[0].wind
    assert wind.std().item() == pytest.approx(0.5, rel=0.05)
    assert wind.mean().abs().item() < 0.03


def test_latency_delays_the_command(vehicle):
    def roll_rate_after(effects, steps):
        sim = Simulator(vehicle, 1, effects=effects)
        c = torch.tensor([vehicle.hover_command()])
        for _ in range(steps):
            sim.step(c, torch.tensor([[1.0, 0.0, 0.0]]))
        return sim.state.w[0, 0].item()

    delayed = {"latency": {"delay": 0.03}}
    assert roll_rate_after(delayed, 3) == 0.0  # three periods of old (hover) commands
    assert roll_rate_after(delayed, 4) == pytest.approx(roll_rate_after({}, 1), rel=1e-6)


def test_state_noise_has_the_set_spread(vehicle):
    sim = Simulator(vehicle, 20000, effects={"state_noise": {"pos_std": 0.01, "vel_std": 0.02}})
    obs = sim.observe()
    assert (obs.p - sim.state.p).std().item() == pytest.approx(0.01, rel=0.03)
    assert (obs.v - sim.state.v).std().item() == pytest.approx(0.02, rel=0.03)
    assert torch.equal(sim.state.p[:, 2], torch.ones(20000))  # the true state is untouched


def test_effects_spec_parsing():
    spec = parse_effects_spec("rotor_drag:k_d=2e-6,ground_effect,motor_asymmetry:scale=1.05/0.95/1/1")
    assert spec == {"rotor_drag": {"k_d": 2e-6}, "ground_effect": {}, "motor_asymmetry": {"scale": [1.05, 0.95, 1.0, 1.0]}}
    with pytest.raises(InputError, match="unknown"):
        parse_effects_spec("rotor_dragg")
    with pytest.raises(InputError, match="rotor_drag.k_x"):
        parse_effects_spec("rotor_drag:k_x=1")
    with pytest.raises(InputError, match="not a number"):
        parse_effects_spec("rotor_drag:k_d=abc")


def test_the_registry_refuses_a_candidate_without_example_and_a_second_name():
    with pytest.raises(TypeError, match="hidden-effect example"):
        class NoExample(Effect):  # noqa: F841 (refused when defined)
            name = "no_example_effect"

            @classmethod
            def fit_spec(cls, vehicle):
                return None
    with pytest.raises(TypeError, match="defined twice"):
        class Again(Effect):  # noqa: F841
            name = "rotor_drag"
    assert "no_example_effect" not in EFFECTS and EFFECTS["rotor_drag"].__name__ == "RotorDrag"


def test_capabilities_take_the_place_of_type_checks(vehicle):
    effects = validate_effects({"latency": {"delay": 0.03}, "state_noise": {}, "battery_sag": {}, "rotor_drag": {}})
    assert [e.name for e in force_effects(effects)] == ["battery_sag", "rotor_drag"]
    assert command_delay(effects) == pytest.approx(0.03)
    assert [n for n, c in EFFECTS.items() if c.candidate] == list(CANDIDATES)
    # an effect that includes another is never fitted with it (either way round)
    assert overlapping("steady_wind", ["linear_drag", "rotor_drag"]) == "rotor_drag"
    assert overlapping("rotor_drag", ["steady_wind"]) == "steady_wind" and overlapping("rotor_drag", ["wind"]) is None
    # battery_sag scales thrust unless the vehicle's thrust map already takes the battery voltage
    aware = load_vehicle(CALIBRATION_DIR / "cf21_imrclab.yaml")
    assert aware.thrust_map.depends_on_voltage and not vehicle.thrust_map.depends_on_voltage
    z = torch.zeros(1, 3)
    for v, scales in ((vehicle, True), (aware, False)):
        x = EffectInputs(p=z, v=z, q=torch.tensor([[1.0, 0, 0, 0]]), v_body=z, w=z, rotor_speed=torch.ones(1, 4),
                         motor_thrust=torch.ones(1, 4), vbat=torch.tensor([3.6]), t=torch.zeros(1), vehicle=v)
        assert (effects[2].thrust_scale(x) is not None) == scales
