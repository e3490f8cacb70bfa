"""The training loop: rollout -> PPO update -> metrics, checkpoints, periodic figure-eight MED.

Output directory (a policy bundle, flyable with ``sfdeploy fly --policy DIR``):
``policy.ts``, ``metadata.json``, ``checkpoint.pt`` (actor, critic and in ``extra``
the optimiser, value normaliser, RNG states, iteration, frames, wall time and
config; all plain tensors/values, loadable with weights_only=True),
``env_state.pt`` (the environments mid-episode, so ``resume`` continues exactly),
``metrics.csv`` (one row per iteration) and ``training_curve.png``. A run of several ranks
(:mod:`.distributed`) writes these from rank 0, and ``env_state.rankR.pt`` from each other rank.
"""

from __future__ import annotations

import copy
import csv
import dataclasses
import datetime
import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import torch

from ..control import PolicyController
from ..errors import InputError
from ..evaluate import BENCHMARK, CaseResult, evaluate
from ..policy import ActionScaling, Actor, Critic, PolicyMetadata, export_bundle
from ..policy.export import CKPT_NAME, LoadedPolicy
from ..policy.safe_load import safe_torch_load
from ..threads import torch_threads
from ..vehicle import VehicleModel
from .config import TrainConfig, config_from_dict
from .distributed import Ranks, rank_seed
from .env import TrainEnv, observation_spec_for
from .ppo import PPO, Batch

ENV_STATE_NAME = "env_state.pt"
METRICS_NAME = "metrics.csv"
RANK_SPREAD_TOLERANCE = 1e-5  # largest parameter difference between ranks at a checkpoint
FIG8_CASE = BENCHMARK[1]  # figure-eight normal, the acceptance case
METRIC_FIELDS = ("iteration", "frames", "wall_time_s", "fps", "rollout_s", "update_s", "mean_reward",
                 "episode_length", "episode_return", "tracking_error", "done_frac", "policy_loss", "value_loss",
                 "approx_kl", "clip_frac", "action_std", "lr", "fig8_normal_med")


@dataclass
class TrainState:
    """Progress counters carried across resumes."""

    iteration: int = 0
    frames: int = 0
    wall_time: float = 0.0  # s of training wall time so far (all sessions)
    rows: list[dict] = field(default_factory=list)


class Trainer:
    """PPO on :class:`TrainEnv` for one vehicle; writes a policy bundle into ``out_dir``.

    ``ranks``: this process's place in a data-parallel run (:mod:`.distributed`); it simulates
    ``cfg.num_envs / ranks.world_size`` environments seeded :func:`~.distributed.rank_seed`.

    A training run owns its process: making a Trainer sets torch's intra-op threads (``cfg.threads``),
    deterministic algorithms (``cfg.deterministic``) and the global seed for the process, since every later
    rollout and update (and a resumed run's reproducibility) depends on them; only the denormal flushing is
    scoped, to :meth:`train`. Code that shares the process with a Trainer sets its own threads afterwards."""

    def __init__(self, vehicle: VehicleModel, cfg: TrainConfig, out_dir: str | Path, *, device: str = "cpu",
                 name: str | None = None, command: str = "", compile_sim: bool = False, ranks: Ranks = Ranks()):
        self.vehicle, self.cfg, self.out, self.ranks = vehicle, cfg, Path(out_dir), ranks
        self.device = torch.device(device)
        self.name = name or self.out.name
        self.command = command
        torch.set_num_threads(cfg.threads)
        if cfg.deterministic:
            torch.use_deterministic_algorithms(True)
        torch.manual_seed(cfg.seed)
        init = start_from(cfg, vehicle) if cfg.init else None
        self.init_provenance = None if init is None else init.provenance
        self.env = TrainEnv(vehicle, rank_config(cfg, ranks), self.device, compile_sim=compile_sim,
                            scaling=None if init is None else init.scaling)
        self.actor = Actor(self.env.actor_obs_dim, tuple(cfg.actor_hidden), 4).to(self.device)
        with torch.no_grad():
            self.actor.log_std.fill_(cfg.ppo.init_log_std)
        self.critic = Critic(self.env.critic_obs_dim, tuple(cfg.critic_hidden)).to(self.device)
        self.critic_warmup = 0  # iterations at the start in which the actor is frozen
        if init is not None:
            self.actor.load_state_dict(init.actor)  # with the bundle's own log_std
            self.critic_warmup = cfg.init_critic_iterations
            if cfg.init_tune == "head":  # the features stay those of the policy it starts from
                for module in (self.actor.input_norm, self.actor.body):
                    module.requires_grad_(False)
        gen = torch.Generator(device=self.device).manual_seed(rank_seed(cfg.seed, ranks.rank) + 1)
        self.ppo = PPO(self.actor, self.critic, cfg.ppo, gen, ranks)
        self.state = TrainState()

    # -- metadata and checkpoints --------------------------------------------
    def metadata(self) -> PolicyMetadata:
        return PolicyMetadata(
            name=self.name, observation=self.env.spec, action=self.env.scaling, hidden=list(self.cfg.actor_hidden),
            control_period=self.cfg.dt, vehicle=self.vehicle,
            provenance={"source": "sfdeploy train (SimpleFlight PPO recipe)", "command": self.command,
                        "iterations": self.state.iteration, "frames": self.state.frames,
                        "wall_time_s": round(self.state.wall_time, 1), "seed": self.cfg.seed,
                        "date": datetime.date.today().isoformat(), "config": self.cfg.to_dict(),
                        **({} if self.init_provenance is None else {"init": self.init_provenance})})

    def save(self) -> None:
        """Write the bundle (with the learner's state in checkpoint.pt), the env state and the metrics
        (rank 0), and this rank's env state; every rank first checks that the ranks hold the same networks."""
        s = self.state
        spread = max(self.ranks.spread(self.actor), self.ranks.spread(self.critic))
        if not spread <= RANK_SPREAD_TOLERANCE:
            raise RuntimeError(f"training ranks diverged: parameters differ by {spread:.3g} at iteration {s.iteration}")
        self.out.mkdir(parents=True, exist_ok=True)
        if self.ranks.main:
            extra = {"iteration": s.iteration, "frames": s.frames, "wall_time": s.wall_time,
                     "config": self.cfg.to_dict(), "ppo": self.ppo.state_dict(), "torch_rng": torch.get_rng_state()}
            export_bundle(self.out, self.metadata(), copy.deepcopy(self.actor), self.critic, extra=extra)
            self.write_metrics()
        env_state = self.env.state_dict()
        if self.ranks.rank:  # rank 0's learner RNG is in the checkpoint
            env_state["learner"] = {"generator": self.ppo.generator.get_state(), "torch_rng": torch.get_rng_state()}
        torch.save(env_state, self.out / env_state_name(self.ranks.rank))

    def resume(self) -> None:
        """Continue from ``out_dir/checkpoint.pt`` (and this rank's env state when present and of this rank's
        number of environments; a run resumed on another number of ranks starts its episodes afresh)."""
        ckpt = self.out / CKPT_NAME
        data = safe_torch_load(ckpt)
        extra = data.get("extra") or {}
        if "ppo" not in extra:
            raise InputError(f"`resume`: {ckpt} has no training state (not written by sfdeploy train)")
        saved = config_from_dict(extra["config"])
        for key in ("num_envs", "rollout_steps", "actor_hidden", "critic_hidden", "attitude", "time_input"):
            if getattr(saved, key) != getattr(self.cfg, key):
                raise InputError(f"`resume`: config {key} is {getattr(self.cfg, key)!r} but the checkpoint was "
                                 f"trained with {getattr(saved, key)!r}")
        try:
            self.actor.load_state_dict(data["actor"])
            self.critic.load_state_dict(data["critic"])
        except RuntimeError as e:
            raise InputError(f"`resume`: {ckpt} does not match the networks ({str(e).splitlines()[0][:80]})") from None
        self.ppo.load_state_dict(extra["ppo"])
        previous = (data.get("metadata") or {}).get("provenance", {}).get("command", "")
        self.command = "\n".join(c for c in (previous, self.command) if c)  # the run's commands, one a line
        torch.set_rng_state(extra["torch_rng"])
        env_file = self.out / env_state_name(self.ranks.rank)
        env_state = safe_torch_load(env_file) if env_file.is_file() else {}
        if env_state and env_state["steps"].shape[0] == self.env.B:
            self.env.load_state_dict(env_state)
            if "learner" in env_state:
                self.ppo.generator.set_state(env_state["learner"]["generator"])
                torch.set_rng_state(env_state["learner"]["torch_rng"])
        self.state = TrainState(int(extra["iteration"]), int(extra["frames"]), float(extra["wall_time"]),
                                read_metrics(self.out / METRICS_NAME, int(extra["iteration"])))

    def write_metrics(self) -> None:
        with open(self.out / METRICS_NAME, "w", newline="") as f:
            w = csv.DictWriter(f, fieldnames=METRIC_FIELDS)
            w.writeheader()
            w.writerows(self.state.rows)

    # -- one iteration --------------------------------------------------------
    @torch.no_grad()
    def rollout(self) -> tuple[Batch, dict]:
        """cfg.rollout_steps steps of every env; truncated episodes bootstrap from their final state."""
        env, T = self.env, self.cfg.rollout_steps
        B = env.B
        obs, cobs = env.observations()
        buf_obs = torch.empty(T, B, obs.shape[-1], device=self.device)
        buf_cobs = torch.empty(T, B, cobs.shape[-1], device=self.device)
        buf_u = torch.empty(T, B, 4, device=self.device)
        buf_logp = torch.empty(T, B, device=self.device)
        buf_r = torch.empty(T, B, device=self.device)
        buf_done = torch.empty(T, B, dtype=torch.bool, device=self.device)
        err = torch.zeros(B, device=self.device)
        env_reward = torch.zeros(B, device=self.device)
        lengths, returns = [], []
        for t in range(T):
            u, logp = self.ppo.sample(obs)
            res = env.step(torch.tanh(u))
            reward = res.reward
            if res.truncated.any():
                reward = reward.clone()
                reward[res.truncated] += self.cfg.ppo.gamma * self.ppo.bootstrap(res.final_critic_obs)
            buf_obs[t], buf_cobs[t], buf_u[t], buf_logp[t] = obs, cobs, u, logp
            buf_r[t], buf_done[t] = reward, res.terminated | res.truncated
            err += res.err_xy
            env_reward += res.reward
            lengths.append(res.done_lengths)
            returns.append(res.done_returns)
            obs, cobs = env.observations()
        lengths_t, returns_t = torch.cat(lengths).double(), torch.cat(returns).double()
        means = self.ranks.mean(torch.stack((env_reward.mean() / T, err.mean() / T, buf_done.float().mean())))
        episodes, length_sum, return_sum = self.ranks.sum(
            torch.stack((torch.tensor(float(len(lengths_t)), dtype=torch.float64, device=self.device),
                         lengths_t.sum(), returns_t.sum()))).tolist()
        stats = {"mean_reward": float(means[0]), "tracking_error": float(means[1]), "done_frac": float(means[2]),
                 "episode_length": length_sum / episodes if episodes else math.nan,
                 "episode_return": return_sum / episodes if episodes else math.nan}
        return Batch(buf_obs, buf_cobs, buf_u, buf_logp, buf_r, buf_done, cobs), stats

    def iterate(self) -> dict:
        """One rollout and one PPO update; returns the metrics row."""
        cfg, s = self.cfg, self.state
        t0 = time.perf_counter()
        if s.iteration > 0 and s.iteration % cfg.pool_refresh == 0:
            self.env.refresh_pool()
        batch, row = self.rollout()
        t1 = time.perf_counter()
        row.update(self.ppo.update(batch, train_actor=s.iteration >= self.critic_warmup))
        t2 = time.perf_counter()
        s.iteration += 1
        s.frames += cfg.frames_per_iteration
        s.wall_time += t2 - t0
        row.update({"iteration": s.iteration, "frames": s.frames, "rollout_s": t1 - t0, "update_s": t2 - t1,
                    "fps": cfg.frames_per_iteration / (t2 - t0), "fig8_normal_med": math.nan})
        if cfg.eval_every and s.iteration % cfg.eval_every == 0 and self.ranks.main:
            t3 = time.perf_counter()
            row["fig8_normal_med"] = self.evaluate((FIG8_CASE,))[0].summary.mean
            s.wall_time += time.perf_counter() - t3
        row["wall_time_s"] = s.wall_time
        row = {k: row.get(k, math.nan) for k in METRIC_FIELDS}
        s.rows.append(row)
        return row

    def done(self) -> bool:
        """Whether total_frames or the time limit is reached (rank 0's clock decides for every rank)."""
        cfg, s = self.cfg, self.state
        return self.ranks.agree(s.frames >= cfg.total_frames or
                                (cfg.time_limit_minutes > 0 and s.wall_time >= 60 * cfg.time_limit_minutes))

    def train(self, on_iteration: Callable[[dict], None] | None = None) -> TrainState:
        """Iterate until total_frames or the time limit; checkpoint every cfg.checkpoint_every iterations and at the end.

        Denormals are flushed to zero while it trains (denormal Adam moments make CPU updates several
        times slower) and set back to IEEE subnormals (torch's default) afterwards: the setting is process-wide,
        and other code in the same process (readers, fits, property tests) needs subnormals."""
        torch.set_flush_denormal(True)
        try:
            while not self.done():
                row = self.iterate()
                if on_iteration is not None:
                    on_iteration(row)
                if self.state.iteration % self.cfg.checkpoint_every == 0:
                    t0 = time.perf_counter()
                    self.save()
                    self.state.wall_time += time.perf_counter() - t0
            self.save()
        finally:
            torch.set_flush_denormal(False)
        return self.state

    # -- evaluation -----------------------------------------------------------
    def controller(self) -> PolicyController:
        """The current actor as a flight controller (same observation/action path as a loaded bundle)."""
        return PolicyController(LoadedPolicy(self.actor.eval(), self.metadata(), self.out))

    def evaluate(self, cases=BENCHMARK, progress: Callable[[str], None] | None = None) -> list[CaseResult]:
        """Benchmark cases flown in the simulator on the training vehicle (no effects beyond its own)."""
        try:
            with torch_threads(1):  # a batch of ~15: more threads only add synchronisation
                return evaluate(self.controller(), self.vehicle, tuple(cases), device=str(self.device),
                                progress=progress)
        finally:
            self.actor.train()


def rank_config(cfg: TrainConfig, ranks: Ranks) -> TrainConfig:
    """The environments of rank ``ranks.rank``: ``num_envs / world_size`` of them, seeded :func:`rank_seed`
    (``cfg`` itself on one rank); InputError when the ranks cannot share ``num_envs`` and the minibatches evenly."""
    if not ranks.distributed:
        return cfg
    n = cfg.num_envs // ranks.world_size
    if n * ranks.world_size != cfg.num_envs or (n * cfg.rollout_steps) % cfg.ppo.minibatches:
        raise InputError(f"config num_envs: {cfg.num_envs} environments do not split into {ranks.world_size} ranks "
                         f"of whole minibatches (each rank's num_envs x rollout_steps must be a multiple of "
                         f"ppo.minibatches = {cfg.ppo.minibatches})")
    return dataclasses.replace(cfg, num_envs=n, seed=rank_seed(cfg.seed, ranks.rank))


def env_state_name(rank: int) -> str:
    """The file of rank ``rank``'s environment state in the output directory."""
    return ENV_STATE_NAME if rank == 0 else f"env_state.rank{rank}.pt"


@dataclass
class InitPolicy:
    """The policy a fine-tuning run starts from: actor weights, the action scaling on the training vehicle
    (retargeted, :mod:`sfdeploy.policy.retarget`) and what to record about it."""

    actor: dict
    scaling: ActionScaling
    provenance: dict


def start_from(cfg: TrainConfig, vehicle: VehicleModel) -> InitPolicy:
    """Read ``cfg.init`` (a bundle directory or checkpoint.pt) for fine-tuning on ``vehicle``: its observation
    layout must be this config's; ``cfg.actor_hidden`` becomes its widths. InputError naming the problem."""
    from ..policy.checkpoint import load_checkpoint
    from ..policy.retarget import deploy_metadata

    src = Path(cfg.init)
    ckpt = src / CKPT_NAME if src.is_dir() else src
    if not ckpt.is_file():
        raise InputError(f"`init` {cfg.init}: no {CKPT_NAME} (expected a policy bundle directory or its checkpoint)")
    data = load_checkpoint(ckpt)
    meta: PolicyMetadata = data["metadata"]
    wanted = observation_spec_for(cfg)
    if meta.observation.to_dict() != wanted.to_dict():
        raise InputError(f"`init` {cfg.init}: policy {meta.name} observes {meta.observation.dim} values "
                         f"(attitude {meta.observation.attitude}, time input {meta.observation.time_repeat}), this "
                         f"config {wanted.dim} (attitude {wanted.attitude}, time input {wanted.time_repeat}): "
                         "another observation layout")
    if abs(meta.control_period - cfg.dt) > 1e-12:
        raise InputError(f"`init` {cfg.init}: policy {meta.name} runs at {meta.control_period} s, this config at {cfg.dt} s")
    deployed, done = deploy_metadata(meta, vehicle)
    cfg.actor_hidden = list(meta.hidden)
    return InitPolicy(data["actor"], deployed.action, {
        "policy": meta.name, "path": str(src), "trained_for": None if meta.vehicle is None else meta.vehicle.name,
        "retargeted": None if done is None else done.to_dict(), "critic_warmup_iterations": cfg.init_critic_iterations})


def saved_config(checkpoint: Path) -> TrainConfig:
    """The config a training checkpoint was written with."""
    extra = safe_torch_load(checkpoint).get("extra") or {}
    if "config" not in extra:
        raise InputError(f"`resume`: {checkpoint} has no training state (not written by sfdeploy train)")
    return config_from_dict(extra["config"])


def read_metrics(path: Path, up_to_iteration: int) -> list[dict]:
    """Rows of a metrics CSV up to an iteration (as floats)."""
    if not path.is_file():
        return []
    with open(path, newline="") as f:
        rows = [{k: float(v) if v not in ("", None) else math.nan for k, v in r.items()} for r in csv.DictReader(f)]
    for r in rows:
        r["iteration"], r["frames"] = int(r["iteration"]), int(r["frames"])
    return [r for r in rows if r["iteration"] <= up_to_iteration]
