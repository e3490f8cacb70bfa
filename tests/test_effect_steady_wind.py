"""steady_wind, the effect added through sfdeploy/effects/ alone: its force against a hand calculation, and
that every consumer finds it through the registry (simulator, ``--effects``, vehicle files, training
configs, ``simulate-log``, the model check's candidates and hidden-effect examples)."""

import json
import math

import pytest
import torch

from sfdeploy.cli.main import main
from sfdeploy.effects import EFFECTS, parse_effects_spec
from sfdeploy.errors import InputError
from sfdeploy.modelcheck import CANDIDATES
from sfdeploy.modelcheck.synth import HIDDEN_EFFECT_EXAMPLES
from sfdeploy.paths import DEFAULT_VEHICLE
from sfdeploy.sim import Simulator
from sfdeploy.train.config import load_config
from sfdeploy.train.env import TrainEnv
from sfdeploy.units import GRAVITY
from sfdeploy.vehicle import load_vehicle
from sfdeploy.vehicle.model import save_vehicle

K_D = 2e-6


def specific_force(vehicle, effects, v=(0.0, 0.0, 0.0)) -> torch.Tensor:
    """(3,) m/s^2 body specific force after one hover step at velocity ``v`` (m/s, world)."""
    sim = Simulator(vehicle, 1, effects=effects)
    sim.reset(v=torch.tensor([list(v)]))
    sim.step(torch.tensor([vehicle.hover_command()]), torch.zeros(1, 3))
    return sim.specific_force[0]


def test_the_rotors_push_back_against_the_airspeed(vehicle):
    w_h = math.sqrt(vehicle.mass * GRAVITY / (4 * vehicle.k_f))  # hover rotor speed, rad/s
    wind = [2.0, -1.0, 0.5]
    f = specific_force(vehicle, {"steady_wind": {"k_d": K_D, "wind": wind}})
    # at rest in a wind w the airspeed is -w: F_xy = -k_d (4 w_h) (0 - w)_xy, along the wind; none along z
    expected = [K_D * 4 * w_h * wind[0] / vehicle.mass, K_D * 4 * w_h * wind[1] / vehicle.mass]
    assert expected[0] > 0 > expected[1]
    assert f[0].item() == pytest.approx(expected[0], rel=1e-3)
    assert f[1].item() == pytest.approx(expected[1], rel=1e-3)
    assert f[2].item() == pytest.approx(GRAVITY, rel=1e-4)
    # drifting with the wind: no airspeed, no drag
    drift = specific_force(vehicle, {"steady_wind": {"k_d": K_D, "wind": wind}}, v=wind)
    assert abs(drift[0].item()) < 1e-4 and abs(drift[1].item()) < 1e-4
    # in still air it is rotor_drag
    still = specific_force(vehicle, {"steady_wind": {"k_d": K_D}}, v=(1.0, 0.5, 0.0))
    drag = specific_force(vehicle, {"rotor_drag": {"k_d": K_D}}, v=(1.0, 0.5, 0.0))
    assert torch.allclose(still, drag, rtol=1e-6, atol=1e-7)


def test_every_consumer_finds_it_through_the_registry(vehicle, tmp_path):
    assert "steady_wind" in EFFECTS and "steady_wind" in CANDIDATES
    hidden, traj, inputs = HIDDEN_EFFECT_EXAMPLES["steady_wind"]
    assert hidden == {"steady_wind": {"k_d": 2e-6, "wind": [1.5, -1.0, 0.0]}} and traj == "agile3d"
    assert parse_effects_spec("steady_wind:k_d=2e-6,wind=1/2/0") == {"steady_wind": {"k_d": 2e-6, "wind": [1.0, 2.0, 0.0]}}
    # a vehicle file with it loads (and one out of range does not)
    path = save_vehicle(vehicle.with_changes(effects={"steady_wind": {"k_d": K_D, "wind": [1.0, 0.0, 0.0]}}),
                        tmp_path / "windy.yaml")
    assert load_vehicle(path).effects["steady_wind"]["wind"] == [1.0, 0.0, 0.0]
    path.write_text(path.read_text().replace("wind: [1.0, 0.0, 0.0]", "wind: [99.0, 0.0, 0.0]"))
    with pytest.raises(InputError, match=r"effects\.steady_wind\.wind\[0\]: 99.0 m/s is outside"):
        load_vehicle(path)
    # a training config flies it
    cfg = load_config(None, ["num_envs=2", "effects.steady_wind={k_d: 2e-6, wind: [2, 0, 0]}"])
    env = TrainEnv(vehicle, cfg)
    assert [e.name for e in env.sim.effects] == ["steady_wind"]


def test_simulate_log_hides_it_and_model_check_finds_it(tmp_path, capsys):
    log = tmp_path / "windy.csv"
    assert main(["simulate-log", "--effects", "steady_wind:k_d=2e-6,wind=1.5/-1/0", "--traj", "agile3d",
                 "--seconds", "8", "--rate", "200", "--seed", "2", "-o", str(log), "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["hidden_effects"] == {"steady_wind": {"k_d": 2e-6,
                                                                                    "wind": [1.5, -1.0, 0.0]}}
    assert main(["model", "check", str(log), "--json"]) == 0
    rep = json.loads(capsys.readouterr().out)
    assert rep["top_candidate"] == "steady_wind" and rep["best_set"]["effects"] == ["steady_wind"]
    fitted = next(c for c in rep["candidates"] if c["name"] == "steady_wind")["fitted"]
    assert fitted["k_d"]["value"] == pytest.approx(2e-6, rel=0.1)
    assert fitted["wind[0]"]["value"] == pytest.approx(1.5, abs=0.2)
    assert fitted["wind[1]"]["value"] == pytest.approx(-1.0, abs=0.2)
    # it includes rotor_drag: with that in the vehicle file the check does not try it, and model add refuses
    with_drag = tmp_path / "with_drag.yaml"
    save_vehicle(load_vehicle(DEFAULT_VEHICLE).with_changes(effects={"rotor_drag": {"k_d": K_D}}), with_drag)
    assert main(["model", "check", str(log), "--vehicle", str(with_drag), "--json"]) == 0
    rep = json.loads(capsys.readouterr().out)
    assert "rotor_drag is in the model" in rep["skipped"]["steady_wind"]
    assert all("steady_wind" not in s["effects"] or "rotor_drag" not in s["effects"] for s in rep["best_set"]["tried"])
    assert main(["model", "add", "steady_wind", "--log", str(log), "--vehicle", str(with_drag),
                 "-o", str(tmp_path / "x.yaml")]) == 2
    assert "take rotor_drag out of the vehicle file first" in capsys.readouterr().err
