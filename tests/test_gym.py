"""The gymnasium environments: the vector env is the training env step for step (observation, reward,
same-step autoreset, episode statistics), passes gymnasium's env checker as one vehicle, is made by
``gymnasium.make_vec``, serves torch tensors, and a minimal policy-gradient loop trains on it."""

from __future__ import annotations

import warnings

import numpy as np
import pytest
import torch

gymnasium = pytest.importorskip("gymnasium")

from sfdeploy.train.config import load_config  # noqa: E402
from sfdeploy.train.env import TrainEnv  # noqa: E402
from sfdeploy.train.gym import ENV_ID, SimpleFlightEnv, SimpleFlightVectorEnv  # noqa: E402

SMALL = ["trajectory_pool=1", "episode_length=25", "threads=1"]


def test_random_actions_step_the_training_env_with_same_step_autoreset(vehicle):
    B, steps = 6, 60
    vec = SimpleFlightVectorEnv(B, vehicle=vehicle, overrides=SMALL + ["seed=4"])
    assert vec.metadata["autoreset_mode"] == gymnasium.vector.AutoresetMode.SAME_STEP
    assert vec.observation_space.shape == (B, 42) and vec.action_space.shape == (B, 4)
    ref = TrainEnv(vehicle, load_config(None, SMALL + ["seed=4", f"num_envs={B}", "ppo.minibatches=1"]))
    obs, _ = vec.reset(seed=4)
    assert np.array_equal(obs, ref.observations()[0].numpy())
    vec.action_space.seed(0)
    returns, ended = np.zeros(B), 0
    for _ in range(steps):
        a = vec.action_space.sample()
        assert vec.action_space.contains(a)
        obs, reward, terminated, truncated, infos = vec.step(a)
        res = ref.step(torch.as_tensor(a))
        assert obs.dtype == np.float32 and vec.observation_space.contains(obs)
        assert np.array_equal(reward, res.reward.numpy()) and np.array_equal(obs, ref.observations()[0].numpy())
        assert np.array_equal(terminated, res.terminated.numpy()) and np.array_equal(truncated, res.truncated.numpy())
        assert infos["tracking_error"].shape == (B,)
        returns += reward
        done = terminated | truncated
        if done.any():
            ended += int(done.sum())
            assert np.array_equal(infos["_episode"], done) and np.array_equal(infos["_final_obs"], done)
            ep = infos["episode"]
            assert np.allclose(ep["r"][done], returns[done], rtol=1e-5)  # the episode's own rewards, summed
            assert np.all(ep["l"][truncated] == 25) and np.all(ep["l"][terminated] <= 25)
            for i in np.flatnonzero(done):
                assert infos["final_obs"][i].shape == (42,) and not np.array_equal(infos["final_obs"][i], obs[i])
            # the next episode starts at rest at (0, 0, 1) where every reference starts
            assert np.allclose(obs[done, 0:3], 0.0, atol=1e-6) and np.allclose(obs[done, 30:33], 0.0)
            returns[done] = 0.0
        else:
            assert "episode" not in infos
    assert ended >= B  # every env ended an episode at least once (25-step episodes)


def test_env_checker_and_make(vehicle):
    from gymnasium.utils.env_checker import check_env

    with warnings.catch_warnings():
        warnings.filterwarnings("error")  # anything the checker says fails the test, but
        warnings.filterwarnings("ignore", message=".*infinity")  # that observations are unbounded (velocity)
        check_env(gymnasium.make(ENV_ID, vehicle=vehicle, overrides=SMALL).unwrapped)
        env = gymnasium.make(ENV_ID, vehicle=vehicle, overrides=SMALL + ["attitude=quat"])
        assert isinstance(env.unwrapped, SimpleFlightEnv)
        check_env(env.unwrapped)
    vec = gymnasium.make_vec(ENV_ID, num_envs=3, vectorization_mode="vector_entry_point", vehicle=vehicle,
                             overrides=SMALL + ["attitude=quat", "time_input=both"])
    assert vec.single_observation_space.shape == (37 + 4,)  # quaternion attitude, time in the actor
    obs, _ = vec.reset(seed=0)
    assert obs.shape == (3, 41)


def test_torch_arrays(vehicle):
    vec = SimpleFlightVectorEnv(4, vehicle=vehicle, overrides=SMALL, arrays="torch")
    obs, _ = vec.reset(seed=1)
    obs2, reward, terminated, truncated, _ = vec.step(torch.zeros(4, 4))
    assert all(isinstance(x, torch.Tensor) for x in (obs, obs2, reward, terminated, truncated))
    assert obs2.shape == (4, 42) and reward.dtype == torch.float32 and terminated.dtype == torch.bool


def test_a_minimal_policy_gradient_loop_trains(vehicle):
    """REINFORCE with a learned baseline on 32 envs: the gymnasium API is all the loop uses."""
    torch.manual_seed(0)
    envs = gymnasium.make_vec(ENV_ID, num_envs=32, vectorization_mode="vector_entry_point", vehicle=vehicle,
                              overrides=SMALL)
    policy = torch.nn.Linear(42, 4)
    baseline = torch.nn.Linear(42, 1)
    log_std = torch.nn.Parameter(torch.full((4,), -1.0))
    opt = torch.optim.Adam([*policy.parameters(), *baseline.parameters(), log_std], lr=1e-2)
    obs, _ = envs.reset(seed=0)
    start = [p.detach().clone() for p in policy.parameters()]
    episodes = []
    for _ in range(3):
        logps, values, rewards = [], [], []
        for _ in range(16):
            o = torch.as_tensor(obs)
            dist = torch.distributions.Normal(policy(o), log_std.exp())
            u = dist.sample()
            obs, r, term, trunc, infos = envs.step(torch.tanh(u).numpy())
            logps.append(dist.log_prob(u).sum(-1))
            values.append(baseline(o).squeeze(-1))
            rewards.append(torch.as_tensor(r))
            if "episode" in infos:
                episodes += list(infos["episode"]["r"][infos["_episode"]])
        ret = torch.stack(rewards).flip(0).cumsum(0).flip(0)  # undiscounted reward-to-go within the rollout
        adv = ret - torch.stack(values)
        loss = -(torch.stack(logps) * adv.detach()).mean() + adv.square().mean()
        opt.zero_grad()
        loss.backward()
        opt.step()
        assert torch.isfinite(loss)
    assert max(float((p.detach() - q).abs().max()) for p, q in zip(policy.parameters(), start)) > 1e-3
    assert len(episodes) >= 32 and all(np.isfinite(episodes))
