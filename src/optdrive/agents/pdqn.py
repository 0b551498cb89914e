"""P-DQN over hybrid options (Algorithm 3): a continuous Delta-v~ and a lateral option.

Hybrid critic twins q(s, (v~, .)) (v~ in, one output per lateral option e, m, ll, lr),
actor mu(s) in [-1, 1] for v~ (reaching the simulator through sigma_pwl on the bounds).
  v~'  = clip(mu'(s') + clip(eps, -c, c), -1, 1)                  (target smoothing)
  o'   = argmax_{o in next_mask} q_1(s', (v~', o))                 (u(s', o_d))
  y    = r + gamma (1 - term) min_i q'_i(s', (v~', o'))
  L_q  = sum_i mean (q_i(s, (v~, o)) - y)^2
  L_mu = -mean sum_{o in O_av_d(s)} q_1(s, (mu(s), o)) + lambda_s mean (mu(s') - v~)^2
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from optdrive.agents.base import (
    Learner,
    LearnerState,
    adam_step,
    epsilon_greedy,
    first_twin,
    smoothed_target_action,
    truncated_gaussian,
    twin_mse,
)
from optdrive.agents.networks import Actor, HybridCritic, apply_twins
from optdrive.agents.targets import (
    clipped_double_option_target,
    hybrid_actor_objective,
    pick,
    smoothness,
)
from optdrive.options.core import LATERAL

_LAT = np.array(LATERAL, np.int32)


class PDQN(Learner):
    def __init__(self, mode, cfg, obs_size):
        super().__init__(mode, cfg, obs_size)
        self.critic = HybridCritic(self.n_choices, cfg.critic_hidden)
        self.actor = Actor(self.cont_dim, cfg.actor_hidden)

    def lateral_available(self, hs):
        """O_av_d(s) (4,) bool: the lateral options available in s (the actor loss's sum)."""
        return hs.status.available[_LAT]

    def init(self, key) -> LearnerState:
        return self.init_actor_critic(key)

    def act_from_noise(self, ls, obs, mask, u, eps, sigma):
        u_cont, u_pick, u_coin = self.split_noise(u)
        v = truncated_gaussian(u_cont, self.actor.apply(ls.actor, obs), sigma)
        q = self.critic.apply(first_twin(ls.critic), obs, v)
        return v, epsilon_greedy(u_pick, u_coin, q, mask, eps)

    def choice_values(self, ls, obs):
        return self.critic.apply(first_twin(ls.critic), obs, self.actor.apply(ls.actor, obs))

    def critic_target(self, ls, b, noise):
        v_next = smoothed_target_action(
            noise["target"], self.actor.apply(ls.actor_target, b["next_obs"]), self.cfg
        )
        q_online = self.critic.apply(first_twin(ls.critic), b["next_obs"], v_next)
        q_target = apply_twins(self.critic, ls.critic_target, b["next_obs"], v_next)
        return clipped_double_option_target(
            q_online, q_target, b["next_mask"], b["reward"], b["terminated"], self.cfg.gamma
        )

    def actor_loss(self, actor, critic, b):
        mu, mu_next = self.actor_on_obs_and_next(actor, b)
        q = self.critic.apply(first_twin(critic), b["obs"], mu)
        smooth = smoothness(mu_next, b["a_cont"])
        return hybrid_actor_objective(q, b["avail"]) + self.cfg.smooth_lambda * smooth

    def update_from_noise(self, ls, b, noise, step):
        y = self.critic_target(ls, b, noise)

        def loss(c):
            q = pick(apply_twins(self.critic, c, b["obs"], b["a_cont"]), b["a_disc"][None])
            return twin_mse(q, y), jnp.mean(q)

        (lq, q_mean), g = jax.value_and_grad(loss, has_aux=True)(ls.critic)
        critic, critic_opt = adam_step(self.tx_critic, ls.critic, g, ls.critic_opt)

        new, la = self.delayed_actor_and_targets(ls, critic, critic_opt, b, step)
        return new, {"critic_loss": lq, "q_mean": q_mean, "actor_loss": la}
