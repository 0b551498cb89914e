"""Hyperparameters of the learners (paper, Table 2) and our exploration schedules.

Every field is documented: the docstrings are the CLI help (`optdrive train --help`).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass


@dataclass(frozen=True)
class AgentConfig:
    """Learner hyperparameters; defaults are the paper's (Table 2) where it gives them."""

    gamma: float = 0.99
    """Discount factor."""
    lr_critic: float = 5e-4
    """Adam learning rate of the critics, eta_q (updated every gradient step)."""
    lr_actor: float = 5e-4
    """Adam learning rate of the actor, eta_mu (continuous and hybrid setups)."""
    actor_stride: int = 2
    """The actor is updated every `actor_stride` gradient steps (TD3's delayed updates)."""
    tau: float = 1e-3
    """Polyak averaging constant of the target networks."""
    target_stride: int = 2
    """The target networks are averaged every `target_stride` gradient steps."""
    batch_size: int = 64
    """Transitions per gradient step."""
    smooth_lambda: float = 1.0
    """lambda_s of the smoothness term mean (mu(s') - a~)^2 (STD3, Algorithm 3). The paper
    gives no value; 1.0 is ours."""
    target_noise: float = 0.2
    """sigma_c of target policy smoothing (TD3's default), in normalised action units."""
    target_noise_clip: float = 0.5
    """c: target smoothing noise is clipped to [-c, c] (TD3's default)."""
    eps_start: float = 1.0
    """epsilon of the epsilon-greedy option choice when the warm-up ends (ours)."""
    eps_end: float = 0.05
    """epsilon after `explore_decay_steps` environment steps past the warm-up (ours)."""
    sigma_start: float = 0.5
    """Std of the truncated Gaussian on continuous actions when the warm-up ends (ours)."""
    sigma_end: float = 0.05
    """That std after `explore_decay_steps` steps past the warm-up (ours)."""
    explore_decay_steps: int = 200_000
    """Environment steps (per seed) over which epsilon and sigma decay linearly (ours)."""
    critic_hidden: tuple[int, ...] = (64, 32)
    """Hidden layer sizes of every critic / Q-network."""
    actor_hidden: tuple[int, ...] = (32, 16, 8)
    """Hidden layer sizes of the actor."""

    def __post_init__(self):
        checks = [
            ("gamma", 0.0 <= self.gamma <= 1.0, "must be in [0, 1]"),
            ("lr_critic", self.lr_critic > 0, "must be > 0"),
            ("lr_actor", self.lr_actor > 0, "must be > 0"),
            ("actor_stride", self.actor_stride >= 1, "must be >= 1"),
            ("tau", 0.0 < self.tau <= 1.0, "must be in (0, 1]"),
            ("target_stride", self.target_stride >= 1, "must be >= 1"),
            ("batch_size", self.batch_size >= 1, "must be >= 1"),
            ("smooth_lambda", self.smooth_lambda >= 0, "must be >= 0"),
            ("target_noise", self.target_noise >= 0, "must be >= 0"),
            ("target_noise_clip", self.target_noise_clip >= 0, "must be >= 0"),
            ("eps_start", 0.0 <= self.eps_start <= 1.0, "must be in [0, 1]"),
            ("eps_end", 0.0 <= self.eps_end <= 1.0, "must be in [0, 1]"),
            ("sigma_start", self.sigma_start >= 0, "must be >= 0"),
            ("sigma_end", self.sigma_end >= 0, "must be >= 0"),
            ("explore_decay_steps", self.explore_decay_steps >= 1, "must be >= 1"),
            ("critic_hidden", all(h >= 1 for h in self.critic_hidden), "sizes must be >= 1"),
            ("actor_hidden", all(h >= 1 for h in self.actor_hidden), "sizes must be >= 1"),
        ]
        for name, ok, why in checks:
            if not ok:
                raise ValueError(f"agent.{name}={getattr(self, name)!r}: {why}")

    def replace(self, **kw) -> AgentConfig:
        return dataclasses.replace(self, **kw)


def exploration(cfg: AgentConfig, steps_after_warmup):
    """(epsilon, sigma) after `steps_after_warmup` (>= 0) environment steps: linear decay."""
    import jax.numpy as jnp

    frac = jnp.clip(jnp.asarray(steps_after_warmup, jnp.float32) / cfg.explore_decay_steps, 0, 1)
    eps = cfg.eps_start + (cfg.eps_end - cfg.eps_start) * frac
    sigma = cfg.sigma_start + (cfg.sigma_end - cfg.sigma_start) * frac
    return eps, sigma
