"""STD3: TD3 with the smoothness term, over the normalised continuous action (the baseline).

Critic twins q(s, a~) (64 x 32), actor mu(s) in [-1, 1]^2 (32 x 16 x 8, tanh); the action
reaches the simulator through sigma_pwl on the state-dependent bounds (in `Env`), so the
learner works in the normalised space throughout.
  y      = r + gamma (1 - term) min_i q'_i(s', clip(mu'(s') + clip(eps, -c, c), -1, 1))
  L_q    = sum_i mean (q_i(s, a~) - y)^2
  L_mu   = -mean q_1(s, mu(s)) + lambda_s mean |mu(s') - a~|^2       (every actor_stride)
  targets <- tau online + (1 - tau) targets                          (every target_stride)
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from optdrive.agents.base import (
    Learner,
    LearnerState,
    adam_step,
    first_twin,
    smoothed_target_action,
    truncated_gaussian,
    twin_mse,
)
from optdrive.agents.networks import Actor, Critic, apply_twins
from optdrive.agents.targets import smoothness, td3_target


class TD3(Learner):
    def __init__(self, mode, cfg, obs_size):
        super().__init__(mode, cfg, obs_size)
        self.critic = Critic(cfg.critic_hidden)
        self.actor = Actor(self.cont_dim, cfg.actor_hidden)

    def init(self, key) -> LearnerState:
        return self.init_actor_critic(key)

    def act_from_noise(self, ls, obs, mask, u, eps, sigma):
        u_cont, _, _ = self.split_noise(u)
        mu = self.actor.apply(ls.actor, obs)
        return truncated_gaussian(u_cont, mu, sigma), jnp.zeros((), jnp.int32)

    def choice_values(self, ls, obs):
        q = self.critic.apply(first_twin(ls.critic), obs, self.actor.apply(ls.actor, obs))
        return jnp.reshape(q, (1,))

    def critic_target(self, ls, b, noise):
        a_next = smoothed_target_action(
            noise["target"], self.actor.apply(ls.actor_target, b["next_obs"]), self.cfg
        )
        q_next = apply_twins(self.critic, ls.critic_target, b["next_obs"], a_next)
        return td3_target(q_next, b["reward"], b["terminated"], self.cfg.gamma)

    def actor_loss(self, actor, critic, b):
        mu, mu_next = self.actor_on_obs_and_next(actor, b)
        q = self.critic.apply(first_twin(critic), b["obs"], mu)
        smooth = smoothness(mu_next, b["a_cont"])
        return -jnp.mean(q) + self.cfg.smooth_lambda * smooth

    def update_from_noise(self, ls, b, noise, step):
        y = self.critic_target(ls, b, noise)

        def loss(c):
            q = apply_twins(self.critic, c, b["obs"], b["a_cont"])
            return twin_mse(q, y), jnp.mean(q)

        (lq, q_mean), g = jax.value_and_grad(loss, has_aux=True)(ls.critic)
        critic, critic_opt = adam_step(self.tx_critic, ls.critic, g, ls.critic_opt)

        new, la = self.delayed_actor_and_targets(ls, critic, critic_opt, b, step)
        return new, {"critic_loss": lq, "q_mean": q_mean, "actor_loss": la}
