import copy

import pytest
import torch
import yaml

from sfdeploy.errors import InputError
from sfdeploy.paths import DEFAULT_VEHICLE
from sfdeploy.vehicle import ThrustMap, load_vehicle, save_vehicle
from sfdeploy.vehicle.commands import collective_thrust_to_command, command_to_collective_thrust
from sfdeploy.vehicle.model import vehicle_from_dict


def test_simpleflight_values(vehicle):
    assert vehicle.mass == 0.0321
    assert vehicle.motor_thrust_max() == pytest.approx(0.1260, abs=1e-4)  # KF
    assert vehicle.k_m * vehicle.max_rotor_speed**2 == pytest.approx(3.88e-3, abs=1e-5)  # KM
    assert vehicle.max_collective_thrust() / vehicle.weight == pytest.approx(1.60, abs=0.01)
    assert vehicle.hover_command() == pytest.approx(0.625, abs=1e-3)


def _raw():
    return yaml.safe_load(DEFAULT_VEHICLE.read_text())


@pytest.mark.parametrize("edit, field", [
    (lambda d: d.pop("mass"), "mass"),
    (lambda d: d.__setitem__("mass", -1.0), "mass"),
    (lambda d: d.__setitem__("mass", "heavy"), "mass"),
    (lambda d: d.__setitem__("inertia", [1e-5, 1e-5]), "inertia"),
    (lambda d: d.__setitem__("inertia", [1e-5, 1e-5, 5e-5]), "inertia"),  # violates the triangle inequality
    (lambda d: d.__setitem__("rotor_directions", [1, 1, 1, 1]), "rotor_directions"),
    (lambda d: d.__setitem__("k_f", 1.0), "k_f"),
    (lambda d: d.__setitem__("thrust_map", {"kind": "magic"}), "thrust_map.kind"),
    (lambda d: d.__setitem__("masss", 1.0), "masss"),
    (lambda d: d["rate_controller"].__setitem__("kp", [1, 2]), "rate_controller.kp"),
    (lambda d: d.__setitem__("effects", {"rotor_drag": {"k_d": -1.0}}), "effects.rotor_drag.k_d"),
    (lambda d: d.__setitem__("k_f", 1e-9), "thrust_map"),  # cannot lift its weight
])
def test_validation_names_the_bad_field(edit, field):
    d = copy.deepcopy(_raw())
    edit(d)
    with pytest.raises(InputError) as e:
        vehicle_from_dict(d)
    assert str(e.value).startswith(field), str(e.value)


def test_malformed_and_missing_files(tmp_path):
    bad = tmp_path / "bad.yaml"
    bad.write_text("mass: [0.03\nname: x")
    with pytest.raises(InputError, match="malformed YAML"):
        load_vehicle(bad)
    with pytest.raises(InputError, match="not found"):
        load_vehicle(tmp_path / "nope.yaml")


def test_save_load_round_trip(vehicle, tmp_path):
    out = save_vehicle(vehicle.with_changes(mass=0.0347), tmp_path / "v.yaml", header="test vehicle")
    again = load_vehicle(out)
    assert again.mass == 0.0347 and again.inertia == vehicle.inertia and again.thrust_map == vehicle.thrust_map
    assert out.read_text().startswith("# test vehicle")


@pytest.mark.parametrize("tm", [
    ThrustMap("simpleflight", (0.126,)),
    ThrustMap("quadratic_pwm", (0.0005, 0.03, 0.1)),
    ThrustMap("cubic_vmotor", (0.0, 0.002, 0.004, 0.0012)),
])
def test_thrust_map_inverse(tm):
    c = torch.linspace(0.05, 1.0, 40, dtype=torch.float64)
    for vbat in (3.7, 4.1):
        f = tm.thrust(c, vbat)
        assert torch.allclose(tm.command(f, vbat), c, atol=1e-6)


def test_collective_thrust_round_trip(vehicle):
    T = torch.tensor([0.1, 0.3149, 0.45])
    c = collective_thrust_to_command(T, vehicle, 4.0)
    assert torch.allclose(c, T / 0.50384, atol=1e-4)
    assert torch.allclose(command_to_collective_thrust(c, vehicle, 4.0), T, atol=1e-6)
