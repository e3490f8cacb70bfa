"""PPO as in SimpleFlight / OmniDrones: clipped surrogate, Huber value loss with value clipping
on normalised returns, GAE, advantage normalisation, separate Adam optimisers for actor and critic.
Optionally (``lr_schedule: adaptive``, as in rsl_rl) the learning rate follows the KL of each
minibatch update: divided by 1.5 above twice ``desired_kl``, multiplied by 1.5 below half of it.

The policy is a tanh-squashed Gaussian: u ~ N(actor.pre_tanh_mean(obs), exp(actor.log_std)),
action = tanh(u). The rollout stores u; the tanh Jacobian is the same for the old and the new
policy at a given u, so the probability ratio is the ratio of the Gaussian densities of u.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch
from torch import nn

from ..policy import Actor, Critic
from .config import PPOConfig
from .distributed import Ranks

LOG_SQRT_2PI = 0.5 * math.log(2 * math.pi)
LR_RANGE = (1e-5, 1e-2)  # bounds of the adaptive learning rate


class ValueNorm(nn.Module):
    """Running mean and variance of the returns (EMA with factor ``beta``, debiased), as OmniDrones' ValueNorm1."""

    def __init__(self, beta: float = 0.995, eps: float = 1e-5):
        super().__init__()
        self.beta, self.eps = beta, eps
        self.register_buffer("running_mean", torch.zeros(()))
        self.register_buffer("running_mean_sq", torch.zeros(()))
        self.register_buffer("debiasing_term", torch.zeros(()))

    def stats(self) -> tuple[torch.Tensor, torch.Tensor]:
        d = self.debiasing_term.clamp(min=self.eps)
        mean = self.running_mean / d
        var = (self.running_mean_sq / d - mean * mean).clamp(min=1e-2)
        return mean, var

    @torch.no_grad()
    def update(self, x: torch.Tensor, ranks: Ranks = Ranks()) -> None:
        """One EMA step with the mean and mean square of ``x`` over every rank."""
        b = self.beta
        mean, mean_sq = ranks.moments(x)
        self.running_mean.mul_(b).add_(mean * (1 - b))
        self.running_mean_sq.mul_(b).add_(mean_sq * (1 - b))
        self.debiasing_term.mul_(b).add_(1 - b)

    def normalize(self, x: torch.Tensor) -> torch.Tensor:
        mean, var = self.stats()
        return (x - mean) / var.sqrt()

    def denormalize(self, x: torch.Tensor) -> torch.Tensor:
        mean, var = self.stats()
        return x * var.sqrt() + mean


def gaussian_log_prob(u: torch.Tensor, mean: torch.Tensor, log_std: torch.Tensor) -> torch.Tensor:
    """Sum over the last axis of log N(u; mean, exp(log_std)^2)."""
    return (-0.5 * ((u - mean) * torch.exp(-log_std)).square() - log_std - LOG_SQRT_2PI).sum(-1)


class GaussianHead(nn.Module):
    """The actor as the policy's Gaussian: obs -> (pre-tanh mean, log std), so that one forward call (the one
    DistributedDataParallel wraps) produces every output the PPO loss differentiates."""

    def __init__(self, actor: Actor):
        super().__init__()
        self.actor = actor

    def forward(self, obs: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        mean = self.actor.pre_tanh_mean(obs)
        return mean, self.actor.log_std.expand_as(mean)


@dataclass
class Batch:
    """One rollout, time-major (T, B, ...): actor and critic observations, pre-tanh actions u,
    their log-probabilities, rewards (with the truncation bootstrap folded in), done flags,
    and the critic observation after the last step (B, Dc)."""

    obs: torch.Tensor
    critic_obs: torch.Tensor
    u: torch.Tensor
    log_prob: torch.Tensor
    reward: torch.Tensor
    done: torch.Tensor
    next_critic_obs: torch.Tensor


def gae(reward: torch.Tensor, value: torch.Tensor, next_value: torch.Tensor, done: torch.Tensor, gamma: float,
        lam: float) -> torch.Tensor:
    """Generalised advantage estimates (T, B); ``done`` ends an episode after that step (no bootstrap across)."""
    T = reward.shape[0]
    adv = torch.zeros_like(reward)
    last = torch.zeros_like(next_value)
    not_done = 1.0 - done.to(reward.dtype)
    for t in reversed(range(T)):
        nv = next_value if t == T - 1 else value[t + 1]
        delta = reward[t] + gamma * nv * not_done[t] - value[t]
        last = delta + gamma * lam * not_done[t] * last
        adv[t] = last
    return adv


class PPO:
    """The learner: sampling actions, value estimates, and the update of actor and critic.

    With several ``ranks`` (:mod:`.distributed`) each holds its own rollout; gradients, return and
    advantage statistics, the KL of the adaptive schedule and the reported statistics are over all."""

    def __init__(self, actor: Actor, critic: Critic, cfg: PPOConfig, generator: torch.Generator,
                 ranks: Ranks = Ranks()):
        self.actor, self.critic, self.cfg, self.ranks = actor, critic, cfg, ranks
        self.policy_head = ranks.wrap(GaussianHead(actor))
        self.value_head = ranks.wrap(critic)
        self.value_norm = ValueNorm(cfg.value_norm_beta).to(next(critic.parameters()).device)
        self.opt_actor = torch.optim.Adam(actor.parameters(), lr=cfg.lr, fused=True)
        self.opt_critic = torch.optim.Adam(critic.parameters(), lr=cfg.lr, fused=True)
        self.generator = generator
        self.lr = cfg.lr

    @torch.no_grad()
    def sample(self, obs: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """(u, log_prob) for a batch of actor observations; the action is tanh(u)."""
        mean = self.actor.pre_tanh_mean(obs)
        log_std = self.actor.log_std.expand_as(mean)
        u = mean + torch.exp(log_std) * torch.randn(mean.shape, generator=self.generator, device=mean.device)
        return u, gaussian_log_prob(u, mean, log_std)

    @torch.no_grad()
    def values(self, critic_obs: torch.Tensor, chunk: int = 65536) -> torch.Tensor:
        """Critic output (normalised value units) for (..., Dc) observations, shape (...)."""
        flat = critic_obs.reshape(-1, critic_obs.shape[-1])
        out = torch.cat([self.critic(flat[i:i + chunk]).squeeze(-1) for i in range(0, len(flat), chunk)])
        return out.reshape(critic_obs.shape[:-1])

    def bootstrap(self, critic_obs: torch.Tensor) -> torch.Tensor:
        """Denormalised value estimates (n,) of final states of truncated episodes."""
        return self.value_norm.denormalize(self.values(critic_obs)) if len(critic_obs) else critic_obs[:, 0]

    def update(self, batch: Batch, train_actor: bool = True) -> dict[str, float]:
        """Four epochs (cfg.epochs) of cfg.minibatches minibatches; returns loss statistics. With
        ``train_actor`` False only the critic learns (the warm-up of a fine-tuning run)."""
        cfg = self.cfg
        v_old_norm = self.values(batch.critic_obs)  # (T, B)
        value = self.value_norm.denormalize(v_old_norm)
        next_value = self.value_norm.denormalize(self.values(batch.next_critic_obs))
        adv = gae(batch.reward, value, next_value, batch.done, cfg.gamma, cfg.gae_lambda)
        ret = adv + value
        self.value_norm.update(ret, self.ranks)
        ret_norm = self.value_norm.normalize(ret)
        adv = self.ranks.standardise(adv)

        N = adv.numel()
        flat = lambda x: x.reshape(N, *x.shape[2:])  # noqa: E731
        obs, cobs, u, logp_old = flat(batch.obs), flat(batch.critic_obs), flat(batch.u), flat(batch.log_prob)
        adv, ret_norm, v_old_norm = flat(adv), flat(ret_norm), flat(v_old_norm)
        mb = N // cfg.minibatches
        huber = nn.HuberLoss(reduction="none", delta=cfg.huber_delta)
        stats = {"policy_loss": 0.0, "value_loss": 0.0, "approx_kl": 0.0, "clip_frac": 0.0,
                 "grad_norm_actor": 0.0, "grad_norm_critic": 0.0}
        n_updates = 0
        for _ in range(cfg.epochs):
            perm = torch.randperm(N, generator=self.generator, device=adv.device)
            for k in range(cfg.minibatches):
                idx = perm[k * mb:(k + 1) * mb]
                with torch.set_grad_enabled(train_actor):  # a frozen actor: no graph (and no DDP reduction)
                    mean, log_std = self.policy_head(obs[idx])
                logp = gaussian_log_prob(u[idx], mean, log_std)
                log_ratio = logp - logp_old[idx]
                ratio = torch.exp(log_ratio)
                a = adv[idx]
                policy_loss = -torch.min(ratio * a, ratio.clamp(1 - cfg.clip, 1 + cfg.clip) * a).mean()
                entropy = (log_std + 0.5 + LOG_SQRT_2PI).sum(-1).mean()  # Gaussian entropy (before tanh)
                actor_loss = policy_loss - cfg.entropy_coef * entropy

                v = self.value_head(cobs[idx]).squeeze(-1)
                v_clipped = v_old_norm[idx] + (v - v_old_norm[idx]).clamp(-cfg.clip, cfg.clip)
                value_loss = torch.max(huber(v, ret_norm[idx]), huber(v_clipped, ret_norm[idx])).mean()

                gn_a = torch.zeros(())
                if train_actor:
                    self.opt_actor.zero_grad(set_to_none=True)
                    actor_loss.backward()
                    gn_a = nn.utils.clip_grad_norm_(self.actor.parameters(), cfg.max_grad_norm)
                    self.opt_actor.step()
                self.opt_critic.zero_grad(set_to_none=True)
                value_loss.backward()
                gn_c = nn.utils.clip_grad_norm_(self.critic.parameters(), cfg.max_grad_norm)
                self.opt_critic.step()

                with torch.no_grad():
                    kl = float(self.ranks.mean(((ratio - 1) - log_ratio).mean()))
                    stats["policy_loss"] += float(policy_loss)
                    stats["value_loss"] += float(value_loss)
                    stats["approx_kl"] += kl
                    stats["clip_frac"] += float(((ratio - 1).abs() > cfg.clip).float().mean())
                    stats["grad_norm_actor"] += float(gn_a)
                    stats["grad_norm_critic"] += float(gn_c)
                n_updates += 1
                if cfg.lr_schedule == "adaptive" and train_actor:
                    self.adapt_lr(kl)
        names = list(stats)
        means = self.ranks.mean(torch.tensor([stats[k] / n_updates for k in names], dtype=torch.float64,
                                             device=adv.device))
        out = dict(zip(names, means.tolist()))
        out["lr"] = self.lr
        out["action_std"] = float(self.actor.log_std.detach().exp().mean())
        out["value_mean"] = float(self.ranks.mean(value.mean()))
        return out

    def adapt_lr(self, kl: float) -> None:
        """The adaptive schedule's step after a minibatch with KL ``kl``."""
        if kl > 2.0 * self.cfg.desired_kl:
            self.set_lr(max(self.lr / 1.5, LR_RANGE[0]))
        elif kl < 0.5 * self.cfg.desired_kl:
            self.set_lr(min(self.lr * 1.5, LR_RANGE[1]))

    def set_lr(self, lr: float) -> None:
        self.lr = lr
        for opt in (self.opt_actor, self.opt_critic):
            for group in opt.param_groups:
                group["lr"] = lr

    # -- resume -------------------------------------------------------------
    def state_dict(self) -> dict:
        return {"opt_actor": self.opt_actor.state_dict(), "opt_critic": self.opt_critic.state_dict(),
                "value_norm": self.value_norm.state_dict(), "generator": self.generator.get_state(), "lr": self.lr}

    def load_state_dict(self, d: dict) -> None:
        """Restore :meth:`state_dict`; the learning rate continues under the adaptive schedule, and is the
        config's under the constant one (so a resume may change it)."""
        self.opt_actor.load_state_dict(d["opt_actor"])
        self.opt_critic.load_state_dict(d["opt_critic"])
        self.value_norm.load_state_dict(d["value_norm"])
        self.generator.set_state(d["generator"])
        self.set_lr(float(d.get("lr", self.cfg.lr)) if self.cfg.lr_schedule == "adaptive" else self.cfg.lr)
