"""``sfdeploy train --init``: fine-tuning starts from a bundle's actor, retargeted to the training vehicle, with the
critic warmed up while the actor is frozen."""

import json

import pytest
import torch

from sfdeploy.cli.main import main
from sfdeploy.paths import DEFAULT_POLICY
from sfdeploy.policy.checkpoint import load_checkpoint

TINY_INIT = ["num_envs=32", "rollout_steps=8", "critic_hidden=[16,16]", "trajectory_pool=1", "eval_every=0",
             "final_eval=false", "threads=1", "ppo.minibatches=4", "ppo.epochs=1"]


def train(out, vehicle, *extra):
    sets = sum((["--set", s] for s in TINY_INIT + list(extra)), [])
    return main(["train", "--init", str(DEFAULT_POLICY), "--vehicle", str(vehicle), "-o", str(out), "--json", *sets])


def test_init_freezes_the_actor_while_the_critic_warms_up_then_learns(vehicle, tmp_path, capsys):
    from sfdeploy.vehicle import save_vehicle

    heavy = tmp_path / "heavy.yaml"
    save_vehicle(vehicle.with_changes(name="cf21_heavy", mass=vehicle.mass * 1.08), heavy)
    released = load_checkpoint(DEFAULT_POLICY / "checkpoint.pt")
    assert train(tmp_path / "warm", heavy, "total_frames=512", "init_critic_iterations=2") == 0
    assert json.loads(capsys.readouterr().out)["iterations"] == 2
    warm = load_checkpoint(tmp_path / "warm" / "checkpoint.pt")
    for k, v in released["actor"].items():  # two iterations of critic warm-up: the actor is the released one
        assert torch.equal(warm["actor"][k], v), k
    meta = warm["metadata"]
    assert meta.hidden == [256, 256, 256] and meta.vehicle.name == "cf21_heavy"
    assert meta.action.thrust_full_scale == pytest.approx(released["metadata"].action.thrust_full_scale * 1.08)
    assert meta.provenance["init"]["policy"] == "simpleflight_released"
    assert meta.provenance["init"]["retargeted"]["thrust_scale"] == pytest.approx(1.08)
    assert "--init policies/simpleflight_released" in meta.provenance["command"]
    # iteration 3 is PPO; init_tune=head: only the output layer and the log std learn, the features stay
    assert train(tmp_path / "tuned", heavy, "total_frames=768", "init_critic_iterations=2", "init_tune=head") == 0
    capsys.readouterr()
    tuned = load_checkpoint(tmp_path / "tuned" / "checkpoint.pt")
    for k, v in released["actor"].items():
        assert torch.equal(tuned["actor"][k], v) != k.startswith(("mean.", "log_std")), k


def test_the_shipped_finetuned_policy_beats_the_retargeted_released_one_in_3d():
    """policies/cf21_imrclab_finetuned on its vehicle (effects on), figure-eight normal: 3-D MED at or below the
    released policy's retargeted to that vehicle, and closer to the reference altitude."""
    from sfdeploy.control import PolicyController
    from sfdeploy.evaluate import BENCHMARK, evaluate
    from sfdeploy.paths import CALIBRATION_DIR, POLICIES_DIR
    from sfdeploy.policy import LoadedPolicy, load_policy
    from sfdeploy.policy.retarget import deploy_metadata
    from sfdeploy.vehicle import load_vehicle

    vehicle = load_vehicle(CALIBRATION_DIR / "cf21_imrclab_jana00.yaml")
    assert set(vehicle.effects) == {"motor_asymmetry", "rotor_drag"}
    released = load_policy(DEFAULT_POLICY)
    meta, done = deploy_metadata(released.metadata, vehicle)
    assert done.thrust_scale == pytest.approx(0.0347 / 0.0321)
    tuned = load_policy(POLICIES_DIR / "cf21_imrclab_finetuned")
    assert tuned.metadata.vehicle.name == vehicle.name and deploy_metadata(tuned.metadata, vehicle)[1] is None
    r = evaluate(PolicyController(LoadedPolicy(released.module, meta, released.path)), vehicle, (BENCHMARK[1],))
    t = evaluate(PolicyController(tuned), vehicle, (BENCHMARK[1],))
    r, t = r[0].summary, t[0].summary
    print(f"figure-eight normal 3-D MED: released retargeted {r.med_3d:.4f}, fine-tuned {t.med_3d:.4f} m; "
          f"z mean {r.z_mean:+.4f}, {t.z_mean:+.4f} m")
    assert t.failures == 0 and t.med_3d <= r.med_3d and abs(t.z_mean) < abs(r.z_mean)
