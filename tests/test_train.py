"""Training: reward terms, observation layout, config errors, env resets and termination, GAE,
a short run that learns to hover, exact resume, and the CLI."""

from __future__ import annotations

import math

import pytest
import torch

from sfdeploy.errors import InputError
from sfdeploy.frames import quat_from_euler, quat_to_rotmat
from sfdeploy.train.config import TrainConfig, load_config
from sfdeploy.train.env import TrainEnv
from sfdeploy.train.ppo import gae
from sfdeploy.train.rewards import r_pos, r_smooth, r_spin, r_up, total_reward
from sfdeploy.train.runner import Trainer

TINY = ["num_envs=32", "rollout_steps=8", "actor_hidden=[16,16]", "critic_hidden=[16,16]", "trajectory_pool=1",
        "eval_every=0", "final_eval=false", "threads=1", "ppo.minibatches=4", "ppo.epochs=2"]


def tiny(*extra: str) -> TrainConfig:
    return load_config(None, TINY + list(extra))


# -- rewards ------------------------------------------------------------------
def test_reward_terms_on_hand_made_states():
    p = torch.tensor([[0.0, 0.0, 1.0], [1.0, 0.0, 1.0]])
    ref = torch.tensor([[0.0, 0.0, 1.0], [0.0, 0.0, 1.0]])
    assert torch.allclose(r_pos(p, ref), torch.tensor([5.0, 5.0 / math.e]))
    assert torch.allclose(r_up(torch.tensor([1.0, 0.0, -1.0])), torch.tensor([0.5, 0.25, 0.1]))
    assert torch.allclose(r_spin(torch.tensor([0.0, 1.0, -2.0])), torch.tensor([0.5, 0.25, 0.5 / 17]))
    a = torch.tensor([[0.0, 0.0, 0.0, 0.5], [0.6, 0.0, 0.8, 0.5]])
    prev = torch.tensor([[0.0, 0.0, 0.0, 0.5], [0.0, 0.0, 0.0, 0.5]])
    prev2 = torch.tensor([[0.0, 0.0, 0.0, 0.5], [-0.6, 0.0, -0.8, 0.5]])
    assert torch.allclose(r_smooth(a, prev, prev2, "diff"), torch.tensor([2.0, 2.0 / math.e]))
    assert torch.allclose(r_smooth(a, prev, prev2, "magnitude"), 2.0 * torch.exp(-a.norm(dim=-1)))
    # jerk: a - 2 prev + prev2 = (0, 0, 0, 0) and (0, 0, 0, 0) + ... = |(0,0,0,0)|, |(0,0,0,0)|
    assert torch.allclose(r_smooth(a, prev, prev2, "jerk"), torch.tensor([2.0, 2.0]))
    assert torch.equal(r_smooth(a, prev, prev2, "none"), torch.zeros(2))
    cfg = TrainConfig().reward
    up = torch.tensor([1.0, 1.0])
    wz = torch.zeros(2)
    r = total_reward(cfg, p, ref, up, wz, a, prev, prev2)
    # perfect hover: 5 + 5 (0.5 + 0.5) + 2 = 12; 1 m off and a unit action step: 5/e (1 + 1) + 2/e
    assert torch.allclose(r, torch.tensor([12.0, 10.0 / math.e + 2.0 / math.e]))


# -- observation layout ---------------------------------------------------------
def test_observation_layout(vehicle):
    env = TrainEnv(vehicle, tiny("num_envs=4"))
    q = quat_from_euler(torch.tensor([0.1, 0.0, 0.0, 0.3]), torch.tensor([0.0, -0.2, 0.0, 0.0]),
                        torch.tensor([0.0, 0.0, 1.0, 2.0]))
    p = torch.tensor([[0.1, -0.2, 0.9], [0.0, 0.0, 1.0], [0.3, 0.3, 1.2], [-0.1, 0.0, 1.0]])
    v = torch.tensor([[0.5, 0.0, -0.1], [0.0, 1.0, 0.0], [0.0, 0.0, 0.2], [-0.3, 0.1, 0.0]])
    env.sim.reset(torch.arange(4), p=p, q=q, v=v)
    env.steps[:] = torch.tensor([0, 7, 100, 999])
    obs, critic = env.observations()
    assert obs.shape == (4, 42) and critic.shape == (4, 46)
    for b in range(4):
        for i in range(10):
            ref = env.ref[b, env.steps[b] + 5 * i]  # 0.05 s apart at dt = 0.01 s
            assert torch.allclose(obs[b, 3 * i:3 * i + 3], ref - p[b], atol=1e-6)
    assert torch.allclose(obs[:, 30:33], v)
    R = quat_to_rotmat(q)
    for k in range(3):  # body x, y, z axes in the world frame, one after the other
        assert torch.allclose(obs[:, 33 + 3 * k:36 + 3 * k], R[:, :, k], atol=1e-6)
    assert torch.equal(critic[:, :42], obs)
    assert torch.allclose(critic[:, 42:], (env.steps.float() / 1000).unsqueeze(-1).expand(4, 4))
    assert TrainEnv(vehicle, tiny("num_envs=4", "attitude=quat")).observations()[0].shape == (4, 37)
    assert [t.shape[-1] for t in TrainEnv(vehicle, tiny("num_envs=4", "time_input=none")).observations()] == [42, 42]
    both = TrainEnv(vehicle, tiny("num_envs=4", "time_input=both"))
    both.steps[:] = torch.tensor([0, 250, 500, 1000])
    obs, critic = both.observations()
    assert obs.shape == (4, 46) and torch.equal(obs, critic) and both.spec.dim == 46
    assert torch.allclose(obs[:, 42:], torch.tensor([0.0, 0.25, 0.5, 1.0]).unsqueeze(-1).expand(4, 4))


# -- config -------------------------------------------------------------------------
@pytest.mark.parametrize("override, key", [
    ("num_env=3", "num_env"), ("ppo.clipp=0.2", "ppo.clipp"), ("num_envs=-1", "num_envs"),
    ("attitude=euler", "attitude"), ("dr.k_g=[0.7,1.3]", "dr.k_g"), ("dr.k_f=[1.3,0.7]", "dr.k_f"),
    ("ppo.gamma=1.5", "ppo.gamma"), ("reward.smoothness=l2", "reward.smoothness"), ("ppo.lr=fast", "ppo.lr"),
    ("effects.no_such=1", "effects.no_such"), ("trajectories.circle=1", "trajectories"),
])
def test_config_errors_name_the_key(override, key):
    with pytest.raises(InputError) as e:
        load_config(None, [override])
    assert f"config {key}" in str(e.value) and "\n" not in str(e.value)


def test_config_yaml_and_defaults(tmp_path):
    cfg = TrainConfig()
    assert (cfg.num_envs, cfg.rollout_steps, cfg.ppo.clip, cfg.ppo.gamma, cfg.ppo.gae_lambda, cfg.ppo.lr) == \
        (8192, 64, 0.1, 0.995, 0.95, 5e-4)
    f = tmp_path / "c.yaml"
    f.write_text("num_envs: 64\nppo:\n  lr: 1e-3\ndr:\n  k_f: [0.7, 1.3]\n")
    cfg = load_config(f, ["ppo.epochs=2"])
    assert (cfg.num_envs, cfg.ppo.lr, cfg.ppo.epochs, cfg.dr) == (64, 1e-3, 2, {"k_f": [0.7, 1.3]})
    f.write_text("num_envs: [1\n")
    with pytest.raises(InputError, match="malformed YAML"):
        load_config(f)


# -- environment ---------------------------------------------------------------------
def test_reset_state_and_domain_randomisation(vehicle):
    env = TrainEnv(vehicle, tiny("num_envs=256", "dr.k_f=[0.7,1.3]", "dr.mass=[0.9,1.1]"))
    s = env.sim.state
    assert torch.allclose(s.p, torch.tensor([0.0, 0.0, 1.0]).expand(256, 3)) and s.v.abs().max() == 0
    rpy = torch.stack([torch.atan2(quat_to_rotmat(s.q)[:, 2, 1], quat_to_rotmat(s.q)[:, 2, 2])])
    assert rpy.abs().max() <= 0.2 * math.pi + 1e-5 and rpy.abs().max() > 0.1 * math.pi
    k = env.sim.k_f / vehicle.k_f
    assert 0.7 <= k.min() < 0.75 and 1.25 < k.max() <= 1.3
    assert 0.9 <= (env.sim.mass / vehicle.mass).min() and (env.sim.mass / vehicle.mass).max() <= 1.1
    # rotors at each env's own hover speed; previous action at the nominal hover thrust
    assert torch.allclose(env.sim.state.rotor_speed[:, 0], env.sim.hover_rotor_speed())
    thrust = env.scaling.to_ctbr(env.prev_action).thrust
    assert torch.allclose(thrust, torch.full((256,), vehicle.weight), rtol=1e-5)


def test_command_uses_the_nominal_model(vehicle):
    """With k_f randomised in the simulator, the same action still gives the nominal model's firmware command."""
    env = TrainEnv(vehicle, tiny("num_envs=64", "dr.k_f=[0.7,1.3]", "reset_tilt=0"))
    env.step(env.hover_action.expand(64, 4).clone())
    cmd = env.sim.motor_command.mean(-1)
    assert torch.allclose(cmd, torch.full((64,), vehicle.hover_command()), atol=2e-3)
    # more k_f than believed climbs, less sinks
    for _ in range(30):
        env.step(env.hover_action.expand(64, 4).clone())
    vz = env.sim.state.v[:, 2]
    hi, lo = env.sim.k_f > 1.1 * vehicle.k_f, env.sim.k_f < 0.9 * vehicle.k_f
    assert (vz[hi] > 0.05).all() and (vz[lo] < -0.05).all()


def test_termination_and_truncation(vehicle):
    env = TrainEnv(vehicle, tiny("num_envs=4", "episode_length=20", "trajectories.polynomial=0",
                                 "trajectories.zigzag=0", "trajectories.hover=1", "reset_tilt=0"))
    env.sim.state.p[1] = torch.tensor([1.5, 0.0, 1.0])  # more than 1 m from the reference
    env.sim.state.p[2] = torch.tensor([0.0, 0.0, 0.05])  # below 0.1 m
    res = env.step(env.hover_action.expand(4, 4).clone())
    assert res.terminated.tolist() == [False, True, True, False]
    assert env.steps.tolist() == [1, 0, 0, 1] and res.done_lengths.tolist() == [1, 1]
    assert torch.allclose(env.sim.state.p[1:3], torch.tensor([0.0, 0.0, 1.0]).expand(2, 3))
    for _ in range(18):
        res = env.step(env.hover_action.expand(4, 4).clone())
        assert not res.truncated.any()
    res = env.step(env.hover_action.expand(4, 4).clone())
    assert res.truncated.tolist() == [True, False, False, True] and not res.terminated.any()
    assert res.final_critic_obs.shape == (2, 46) and torch.allclose(res.final_critic_obs[:, 42:], torch.ones(2, 4))
    assert env.steps.tolist() == [0, 19, 19, 0]


def test_gae_against_hand_computation():
    r = torch.tensor([[1.0], [2.0], [3.0]])
    v = torch.tensor([[0.5], [1.0], [1.5]])
    done = torch.tensor([[False], [True], [False]])
    nv = torch.tensor([2.0])
    g, lam = 0.9, 0.8
    d2 = 3.0 + g * 2.0 - 1.5
    d1 = 2.0 - 1.0  # episode ends after step 1: no bootstrap
    d0 = 1.0 + g * 1.0 - 0.5
    expect = torch.tensor([[d0 + g * lam * d1], [d1], [d2]])
    assert torch.allclose(gae(r, v, nv, done, g, lam), expect)


# -- learning, resume, export -------------------------------------------------------------
@torch.no_grad()
def greedy_return(tr: Trainer, steps: int = 200) -> float:
    """Mean return of the deterministic policy tanh(mean) over ``steps`` from fresh resets (0 after a crash)."""
    env = tr.env
    env.reset(torch.arange(env.B))
    alive, ret = torch.ones(env.B, dtype=torch.bool), torch.zeros(env.B)
    for _ in range(steps):
        res = env.step(tr.actor(env.observations()[0]))
        ret += res.reward * alive
        alive &= ~(res.terminated | res.truncated)
    env.reset(torch.arange(env.B))
    return float(ret.mean())


HOVER_ITERATIONS = 80
HOVER_MARGIN = 1.2


def test_short_run_learns_to_hover(vehicle, tmp_path):
    """80 iterations (164 k frames) on the hover task more than pay back: greedy return after > 1.2 x before.

    No CPU reproduces another's training trajectory (float rounding changes the actions sampled and
    all that follows), so the margin has to hold over seeds, as it must over CPUs. Measured with this
    test's run at seed=0..9, torch threads 1, Intel Xeon AVX-512 (2026-12-15): after / before =
    2.81, 3.22, 3.17, 1.35, 2.81, 2.05, 3.98, 2.87, 2.12, 1.94 (before 462 .. 662, after 649 .. 1980):
    the margin 1.2 is 11 % below the smallest. Threads 2 changes the trajectory as a seed does: 2.83, 1.83,
    2.38, 1.47, 1.68, 3.61, 3.92, 1.94, 1.82, 1.62 over the same seeds (20 runs in all: 1.35 .. 3.98).
    The 20-iteration run this test had before gave 1.01 .. 1.28 x over seeds 0..9 (seed 0: 662.5 ->
    668.0, the failure that started issue 11).
    """
    cfg = tiny("num_envs=128", "rollout_steps=16", "trajectories.polynomial=0", "trajectories.zigzag=0",
               "trajectories.hover=1", "reset_tilt=0", "ppo.lr=3e-3", "ppo.epochs=4",
               f"total_frames={HOVER_ITERATIONS * 128 * 16}", "checkpoint_every=1000")
    tr = Trainer(vehicle, cfg, tmp_path / "hover")
    before = greedy_return(tr)
    state = tr.train()
    after = greedy_return(tr)
    assert state.iteration == HOVER_ITERATIONS and after > HOVER_MARGIN * before, (before, after)


def test_resume_matches_an_uninterrupted_run(vehicle, tmp_path):
    cfg = tiny("total_frames=1024", "checkpoint_every=2", "pool_refresh=3")  # 4 iterations of 256 frames
    straight = Trainer(vehicle, cfg, tmp_path / "a")
    straight.train()
    first = Trainer(vehicle, tiny("total_frames=512", "checkpoint_every=2", "pool_refresh=3"), tmp_path / "b")
    first.train()
    resumed = Trainer(vehicle, cfg, tmp_path / "b")
    resumed.resume()
    assert resumed.state.iteration == 2
    resumed.train()
    assert resumed.state.iteration == 4
    for a, b in zip(straight.actor.state_dict().values(), resumed.actor.state_dict().values()):
        assert torch.equal(a, b)
    assert [r["mean_reward"] for r in straight.state.rows] == [r["mean_reward"] for r in resumed.state.rows]


@pytest.mark.parametrize("time_input, dim", [("critic", 42), ("both", 46)])
def test_trained_bundle_flies_like_an_imported_policy(vehicle, tmp_path, time_input, dim):
    from sfdeploy.control import PolicyController
    from sfdeploy.evaluate import rollout
    from sfdeploy.policy import load_policy
    from sfdeploy.trajectories import make_trajectory

    tr = Trainer(vehicle, tiny("total_frames=256", f"time_input={time_input}"), tmp_path / "p")
    tr.train()
    pol = load_policy(tmp_path / "p")
    assert pol.metadata.hidden == [16, 16] and pol.metadata.observation.dim == dim
    assert pol.metadata.provenance["frames"] == 256
    obs = torch.randn(5, dim)
    with torch.inference_mode():  # as the flight loop runs it
        assert torch.allclose(pol.module(obs), tr.actor.cpu()(obs), atol=1e-6)
    ro = rollout(PolicyController(pol), vehicle, make_trajectory("figure8", "normal", laps=0.05))
    assert ro.pos.shape == (1, 28, 3)


def test_cli_train_and_its_errors(tmp_path, capsys):
    from sfdeploy.cli.main import main

    out = tmp_path / "cli"
    args = ["train", "-o", str(out), *sum((["--set", s] for s in TINY + ["total_frames=256"]), [])]
    assert main(args) == 0
    text = capsys.readouterr().out
    assert "trained 1 iterations" in text
    for f in ("policy.ts", "metadata.json", "checkpoint.pt", "metrics.csv", "training_curve.png", "README.md"):
        assert (out / f).is_file(), f
    assert "sfdeploy train --vehicle calibration/crazyflie21_simpleflight.yaml" in (out / "README.md").read_text()
    assert main(args) == 2  # the directory already holds a policy
    assert "already holds a policy" in capsys.readouterr().err
    assert main(["train", "-o", str(out), "--resume", "--set", "total_frames=512", "--json"]) == 0
    assert '"iterations": 2' in capsys.readouterr().out
    readme = (out / "README.md").read_text()  # both commands of the run, in order
    assert readme.index("--set total_frames=256") < readme.index("--resume --set total_frames=512")
    assert main(["train", "-o", str(tmp_path / "x"), "--set", "ppo.nope=1"]) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: config ppo.nope: unknown key") and err.count("\n") == 1
