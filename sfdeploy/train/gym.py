"""The training environment as gymnasium environments (gymnasium >= 1.0, the optional extra ``[gym]``).

:class:`SimpleFlightVectorEnv` is a ``gymnasium.vector.VectorEnv`` over :class:`~.env.TrainEnv`: the
batched simulator with SimpleFlight's actor observation (10 future reference offsets, velocity,
attitude; 42 values with the rotation matrix), action (4 values in [-1, 1]: body rates x pi rad/s,
thrust clamp((a3 + 1) / 2, 0, 0.9) of full thrust) and reward (:mod:`.rewards`), every paper factor set
by the same :class:`~.config.TrainConfig` as ``sfdeploy train``. It resets an ended episode within
the step (``AutoresetMode.SAME_STEP``): the step returns the new episode's first observation and the
ended one's last in ``infos["final_obs"]`` (an object array, ``infos["_final_obs"]`` its mask), and
``infos["episode"]`` holds ``r`` (return), ``l`` (length, steps) and ``t`` (wall time, s) of the
episodes that ended (mask ``infos["_episode"]``), as ``gymnasium.wrappers.vector.RecordEpisodeStatistics``
writes them (so that wrapper is not needed). ``infos["tracking_error"]`` is each env's x-y distance to
its reference after the step, m. Arrays are numpy (float32) by default, or torch tensors on the
env's device with ``arrays="torch"`` (no copies, for GPU training).

:class:`SimpleFlightEnv` is one vehicle as a ``gymnasium.Env`` (what gymnasium's env checker checks).
Importing this module registers both as ``sfdeploy/SimpleFlight-v0``: ``gymnasium.make(ENV_ID)``,
``gymnasium.make_vec(ENV_ID, num_envs=N, vectorization_mode="vector_entry_point")``; keyword arguments
(``overrides=["attitude=quat"]``, ``device="cuda"``...) are passed on.
"""

from __future__ import annotations

import copy
import dataclasses
import time
from typing import Any

import numpy as np
import torch

try:
    import gymnasium
    from gymnasium import spaces
    from gymnasium.vector import AutoresetMode, VectorEnv
    from gymnasium.vector.utils import batch_space
except ImportError as e:  # pragma: no cover - depends on the installation
    raise ImportError("sfdeploy.train.gym needs gymnasium >= 1.0: pip install 'sfdeploy[gym]'") from e

from ..errors import InputError
from ..paths import DEFAULT_VEHICLE
from ..vehicle import VehicleModel, load_vehicle
from .config import TrainConfig, set_value
from .env import TrainEnv

ARRAYS = ("numpy", "torch")
ENV_ID = "sfdeploy/SimpleFlight-v0"


class SimpleFlightVectorEnv(VectorEnv):
    """``num_envs`` SimpleFlight quadrotors (``cfg.num_envs`` when None) of ``vehicle`` (the SimpleFlight
    Crazyflie when None), configured by ``config`` or by ``overrides`` (``key=value`` as ``--set``)."""

    metadata = {"autoreset_mode": AutoresetMode.SAME_STEP, "render_modes": []}

    def __init__(self, num_envs: int | None = None, *, vehicle: VehicleModel | None = None,
                 config: TrainConfig | None = None, overrides: list[str] | None = None,
                 device: str | torch.device = "cpu", arrays: str = "numpy"):
        if arrays not in ARRAYS:
            raise InputError(f"arrays {arrays!r}: expected one of {', '.join(ARRAYS)}")
        cfg = copy.deepcopy(config) if config is not None else TrainConfig()
        for assignment in overrides or []:
            set_value(cfg, assignment)
        if num_envs is not None:
            cfg.num_envs = num_envs
        cfg.ppo.minibatches = 1  # no learner here: the batch need not split into its minibatches
        cfg.validate()
        self.cfg, self.vehicle = cfg, vehicle or load_vehicle(DEFAULT_VEHICLE)
        self.device, self.arrays = torch.device(device), arrays
        self.env = self._make_env(cfg.seed)
        self.num_envs = self.env.B
        dim = self.env.actor_obs_dim
        self.single_observation_space = spaces.Box(-np.inf, np.inf, (dim,), np.float32)
        self.single_action_space = spaces.Box(-1.0, 1.0, (4,), np.float32)
        self.observation_space = batch_space(self.single_observation_space, self.num_envs)
        self.action_space = batch_space(self.single_action_space, self.num_envs)
        self._episode_start = np.full(self.num_envs, time.perf_counter())

    def _make_env(self, seed: int) -> TrainEnv:
        return TrainEnv(self.vehicle, dataclasses.replace(self.cfg, seed=seed), self.device, final_observations=True)

    def _out(self, x: torch.Tensor) -> Any:
        return x if self.arrays == "torch" else x.detach().cpu().numpy()

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        """Reset every env (a new seed redraws everything from it), or those of ``options["reset_mask"]``."""
        super().reset(seed=seed)
        mask = (options or {}).get("reset_mask")
        if seed is not None:
            self.env = self._make_env(seed)
            self._episode_start[:] = time.perf_counter()
        else:
            ids = (torch.arange(self.num_envs, device=self.device) if mask is None else
                   torch.as_tensor(np.asarray(mask, dtype=bool)).nonzero().squeeze(-1).to(self.device))
            self.env.reset(ids)
            self._episode_start[ids.cpu().numpy()] = time.perf_counter()
        return self._out(self.env.observations()[0]), {}

    def step(self, actions: Any):
        """One control period of every env; actions (num_envs, 4), clipped to [-1, 1]."""
        a = torch.as_tensor(actions, dtype=torch.float32, device=self.device).reshape(self.num_envs, 4).clamp(-1, 1)
        res = self.env.step(a)
        obs = self.env.observations()[0]
        infos: dict[str, Any] = {"tracking_error": self._out(res.err_xy)}
        done = (res.terminated | res.truncated).cpu().numpy()
        if done.any():
            ids = np.flatnonzero(done)
            now = time.perf_counter()
            final = np.full(self.num_envs, None, dtype=object)
            for k, i in enumerate(ids):
                final[i] = self._out(res.final_obs[k])
            r, l, t = np.zeros(self.num_envs), np.zeros(self.num_envs, dtype=np.int64), np.zeros(self.num_envs)
            r[ids], l[ids] = res.done_returns.cpu().numpy(), res.done_lengths.cpu().numpy()
            t[ids] = np.round(now - self._episode_start[ids], 6)
            self._episode_start[ids] = now
            infos.update({"final_obs": final, "_final_obs": done, "final_info": {}, "_final_info": done,
                          "episode": {"r": r, "l": l, "t": t}, "_episode": done})
        return self._out(obs), self._out(res.reward), self._out(res.terminated), self._out(res.truncated), infos


class SimpleFlightEnv(gymnasium.Env):
    """One SimpleFlight quadrotor as a ``gymnasium.Env`` (numpy arrays; arguments as the vector env's)."""

    metadata = {"render_modes": []}

    def __init__(self, **kwargs: Any):
        self.vec = SimpleFlightVectorEnv(1, **{**kwargs, "arrays": "numpy"})
        self.observation_space = self.vec.single_observation_space
        self.action_space = self.vec.single_action_space

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        super().reset(seed=seed)
        obs, info = self.vec.reset(seed=seed, options=options)
        return obs[0], info

    def step(self, action: Any):
        obs, reward, terminated, truncated, infos = self.vec.step(np.asarray(action).reshape(1, 4))
        if terminated[0] or truncated[0]:  # the episode's own last observation, not the next one's first
            obs = infos["final_obs"][0][None]
        return obs[0], float(reward[0]), bool(terminated[0]), bool(truncated[0]), \
            {"tracking_error": float(infos["tracking_error"][0])}


if ENV_ID not in gymnasium.registry:
    gymnasium.register(ENV_ID, entry_point=f"{__name__}:SimpleFlightEnv",
                       vector_entry_point=f"{__name__}:SimpleFlightVectorEnv")
