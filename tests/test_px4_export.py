"""``sfdeploy export --platform air``: the companion-computer bundle, its check, and ``fly`` taking its vehicle."""

import json
import re

import pytest
import torch
import yaml
from px4_helpers import AIR, export_air_bundle

from sfdeploy.cli.main import main
from sfdeploy.errors import InputError
from sfdeploy.logs import read_flight_log
from sfdeploy.paths import DEFAULT_POLICY
from sfdeploy.policy import load_policy
from sfdeploy.policy.export import bundle_vehicle_path
from sfdeploy.px4.bundle import check_bundle, load_bundle_thrust
from sfdeploy.px4.thrust import px4_thrust_for
from sfdeploy.vehicle import load_vehicle


@pytest.fixture(scope="module")
def bundle(tmp_path_factory):
    return export_air_bundle(tmp_path_factory.mktemp("export") / "air_bundle")


def test_a_crazyflie_policy_is_retargeted_and_refused_with_its_raw_newtons(tmp_path, capsys):
    assert main(["export", str(DEFAULT_POLICY), "--platform", "air", "--no-retarget", "-o", str(tmp_path / "b")]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and err.startswith("error: policy simpleflight_released with its raw Newtons on "
                                                   "air_px4_250 reaches thrust-to-weight 0.04 (< 1.1)"), err
    assert not (tmp_path / "b").exists()
    assert main(["export", str(DEFAULT_POLICY), "--platform", "air", "-o", str(tmp_path / "d")]) == 0  # the default
    assert "retargeted simpleflight_released: thrust x 37.3832" in capsys.readouterr().out
    assert main(["export", str(DEFAULT_POLICY / "policy.ts"), "--platform", "air", "-o", str(tmp_path / "c")]) == 2
    assert "expected a bundle directory with checkpoint.pt" in capsys.readouterr().err


def test_bundle_contents(bundle):
    assert sorted(p.name for p in bundle.iterdir()) == ["checkpoint.pt", "metadata.json", "policy.ts", "px4_thrust.yaml",
                                                         "vehicle.yaml"]
    air = load_vehicle(AIR)
    assert load_vehicle(bundle / "vehicle.yaml").to_dict() == air.to_dict()
    assert load_bundle_thrust(bundle) == px4_thrust_for(air)
    shown = dict(re.findall(r"(THR_MDL_FAC|MPC_THR_HOVER) = ([-+.e\d]+)", (bundle / "px4_thrust.yaml").read_text()))
    assert {k: float(v) for k, v in shown.items()} == pytest.approx({"THR_MDL_FAC": 0.6786, "MPC_THR_HOVER": 0.1544},
                                                                    abs=1e-4)  # the parameters to set, as numbers
    meta, released = load_policy(bundle).metadata, load_policy(DEFAULT_POLICY).metadata
    assert meta.vehicle.name == "air_px4_250" and meta.provenance["retargeted"]["from_vehicle"] == released.vehicle.name
    assert meta.action.thrust_full_scale == pytest.approx(released.action.thrust_full_scale * 1.2 / 0.0321)
    assert json.loads((bundle / "metadata.json").read_text())["vehicle"]["name"] == "air_px4_250"


def test_bundle_check_runs_the_policy(bundle, tmp_path):
    c = check_bundle(bundle)
    assert c["finite"] and -1.0 <= c["action_min"] < c["action_max"] <= 1.0
    # hovering at the figure-eight start the policy asks for about the weight: PX4 thrust near MPC_THR_HOVER
    assert c["hover_thrust_N"] == pytest.approx(11.772, rel=0.15)
    assert c["hover_px4_thrust"] == pytest.approx(c["px4_hover_thrust"], rel=0.15)
    broken = tmp_path / "broken"
    broken.mkdir()
    for f in ("checkpoint.pt", "metadata.json", "vehicle.yaml"):
        (broken / f).write_bytes((bundle / f).read_bytes())
    with pytest.raises(InputError, match="no px4_thrust.yaml"):
        check_bundle(broken)
    (broken / "px4_thrust.yaml").write_text(yaml.safe_dump({"n_motors": 4}))
    with pytest.raises(InputError, match="missing or malformed"):
        check_bundle(broken)


def test_fly_takes_the_bundle_vehicle(bundle, tmp_path, capsys):
    assert bundle_vehicle_path(bundle) == bundle / "vehicle.yaml"
    assert bundle_vehicle_path(bundle / "policy.ts") == bundle / "vehicle.yaml"
    assert bundle_vehicle_path(DEFAULT_POLICY) is None
    assert main(["fly", "--policy", str(bundle), "--traj", "figure8", "--laps", "1", "--no-plot", "-o", str(tmp_path),
                 "--name", "f", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["completed"] and out["med_m"] < 0.08  # one lap, including the start from hover
    log = read_flight_log(tmp_path / "f" / "flight.csv")
    assert log.meta["vehicle"] == "air_px4_250" and log.meta["vehicle_file"] == str(bundle / "vehicle.yaml")
    # the simulated Air's motors: PX4 outputs through THR_MDL_FAC, hover near u = 0.30
    assert float(torch.tensor(log["m1"]).median()) == pytest.approx(0.30, abs=0.05)
