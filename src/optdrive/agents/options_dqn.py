"""Intra-option clipped double DQN, pruned to the open options (Algorithms 1 and 2).

One Q-network twin pair q(s, .) with one output per master choice: the 6 single options,
or the 16 combined pairs (a = 4 i_v + i_d). The target's next choice is the greedy one of
twin 1 among `next_mask`, the open choices in s' given the options active in s:
  single:   O_av(s') where s' terminates o, else {o}                (u(s', o), Alg. 1)
  combined: O_av_v(s', o_v) x O_av_d(s', o_d)                       (the 4 cases, Alg. 2)
  y   = r + gamma (1 - term) min_i q'_i(s', argmax_{o' in next_mask} q_1(s', o'))
  L_q = sum_i mean (q_i(s, o) - y)^2;  targets averaged every target_stride steps.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from optdrive.agents.base import (
    Learner,
    LearnerState,
    adam_step,
    epsilon_greedy,
    every,
    first_twin,
    polyak,
    twin_mse,
)
from optdrive.agents.networks import QNetwork, apply_twins, init_twins
from optdrive.agents.targets import clipped_double_option_target, pick


class OptionsDQN(Learner):
    """The options and combined setups (one output per choice of the mode's mask)."""

    def __init__(self, mode, cfg, obs_size):
        super().__init__(mode, cfg, obs_size)
        self.qnet = QNetwork(self.n_choices, cfg.critic_hidden)

    def init(self, key) -> LearnerState:
        critic = init_twins(self.qnet, key, jnp.zeros(self.obs_size))
        return LearnerState(critic, critic, self.tx_critic.init(critic), {}, {}, {})

    def act_from_noise(self, ls, obs, mask, u, eps, sigma):
        _, u_pick, u_coin = self.split_noise(u)
        q = self.qnet.apply(first_twin(ls.critic), obs)
        return jnp.zeros(0, jnp.float32), epsilon_greedy(u_pick, u_coin, q, mask, eps)

    def choice_values(self, ls, obs):
        return self.qnet.apply(first_twin(ls.critic), obs)

    def critic_target(self, ls, b):
        q_online = self.qnet.apply(first_twin(ls.critic), b["next_obs"])
        q_target = apply_twins(self.qnet, ls.critic_target, b["next_obs"])
        return clipped_double_option_target(
            q_online, q_target, b["next_mask"], b["reward"], b["terminated"], self.cfg.gamma
        )

    def update_from_noise(self, ls, b, noise, step):
        y = self.critic_target(ls, b)

        def loss(c):
            q = pick(apply_twins(self.qnet, c, b["obs"]), b["a_disc"][None])
            return twin_mse(q, y), jnp.mean(q)

        (lq, q_mean), g = jax.value_and_grad(loss, has_aux=True)(ls.critic)
        critic, critic_opt = adam_step(self.tx_critic, ls.critic, g, ls.critic_opt)
        c_t = every(
            step,
            self.cfg.target_stride,
            lambda t: polyak(t, critic, self.cfg.tau),
            ls.critic_target,
        )
        new = ls.replace(critic=critic, critic_target=c_t, critic_opt=critic_opt)
        return new, {"critic_loss": lq, "q_mean": q_mean, "actor_loss": jnp.full((), jnp.nan)}
