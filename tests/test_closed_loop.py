"""docs/closed_loop.md with tiny budgets: fly the released policy on a vehicle the user does not know, calibrate and
check the model on that flight's log, fly again retargeted to the new file, fine-tune for it and fly again. The
3-D error falls at step 4, and each step's output is the next step's input."""

import contextlib
import io
import json

import pytest

from sfdeploy.cli.main import main
from sfdeploy.logs import read_flight_log
from sfdeploy.paths import CALIBRATION_DIR, DEFAULT_POLICY, DEFAULT_VEHICLE
from sfdeploy.vehicle import load_vehicle

TRUTH = CALIBRATION_DIR / "closed_loop_truth.yaml"
FLIGHT = ["--traj", "figure8", "--laps", "1.5", "--skip-laps", "0", "--no-plot"]


def run_json(*args):
    out = io.StringIO()
    with contextlib.redirect_stdout(out):
        assert main([*args, "--json"]) == 0, args
    return json.loads(out.getvalue())


def test_the_closed_loop_lowers_the_flight_error(tmp_path):
    truth = load_vehicle(TRUTH)
    # 1) the released policy, the link believing the nominal model
    f1 = run_json("fly", "--vehicle", str(TRUTH), "--calibration", str(DEFAULT_VEHICLE), *FLIGHT, "-o", str(tmp_path),
                  "--name", "step1")
    assert f1["retargeted"] is None and f1["z_mean_m"] < -0.05  # 8 % heavier, 5 % weaker motors: it sags
    # 2) calibrate from that flight's log (the mass is weighed)
    s2 = tmp_path / "step2.yaml"
    run_json("calibrate", "flight", f1["log"], "--mass", str(truth.mass), "--from", str(DEFAULT_VEHICLE), "-o", str(s2))
    assert load_vehicle(s2).k_f == pytest.approx(truth.k_f, rel=0.01)
    # 3) model check names the hidden effects; model add puts them into the vehicle file
    check = run_json("model", "check", f1["log"], "--vehicle", str(s2))
    significant = {c["name"] for c in check["candidates"] if c["significant"]}
    assert {"rotor_drag", "induced_inflow"} <= significant, significant
    s3a, s3 = tmp_path / "step3a.yaml", tmp_path / "step3.yaml"
    run_json("model", "add", "rotor_drag", "--log", f1["log"], "--vehicle", str(s2), "-o", str(s3a))
    run_json("model", "add", "induced_inflow", "--log", f1["log"], "--vehicle", str(s3a), "-o", str(s3))
    assert set(load_vehicle(s3).effects) == {"rotor_drag", "induced_inflow"}
    # 4) fly again, the link believing the new file: retargeted to it, the error falls
    f4 = run_json("fly", "--vehicle", str(TRUTH), "--calibration", str(s3), *FLIGHT, "-o", str(tmp_path),
                  "--name", "step4")
    assert f4["retargeted"]["to_vehicle"] == "step3" and f4["retargeted"]["to_mass_kg"] == pytest.approx(truth.mass)
    print(f"3-D MED: step 1 {f1['med_3d_m']:.4f} m, step 4 {f4['med_3d_m']:.4f} m")
    assert f4["med_3d_m"] < 0.6 * f1["med_3d_m"] and abs(f4["z_mean_m"]) < 0.5 * abs(f1["z_mean_m"])
    # 5) fine-tune for the new file (here only the critic's warm-up: the actor is the released one) and fly it
    ft = tmp_path / "finetuned"
    sets = ["num_envs=32", "rollout_steps=8", "critic_hidden=[16,16]", "trajectory_pool=1", "eval_every=0",
            "final_eval=false", "threads=1", "ppo.minibatches=4", "ppo.epochs=1", "total_frames=256"]
    run_json("train", "--init", str(DEFAULT_POLICY), "--vehicle", str(s3), "-o", str(ft), *sum((["--set", s] for s in sets), []))
    f5 = run_json("fly", "--policy", str(ft), "--vehicle", str(TRUTH), "--calibration", str(s3), *FLIGHT,
                  "-o", str(tmp_path), "--name", "step5")
    assert f5["retargeted"] is None  # trained for step3.yaml: its thrust scaling is already that vehicle's
    assert read_flight_log(f5["log"]).meta["action_scaling"] == read_flight_log(f4["log"]).meta["action_scaling"]
    assert f5["med_3d_m"] == pytest.approx(f4["med_3d_m"], abs=1e-6)  # the same actor flies the same flight
