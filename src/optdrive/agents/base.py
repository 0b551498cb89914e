"""What the learners share: their state, behaviour-policy sampling, Adam and Polyak steps.

A learner is an object of pure methods over a `LearnerState` pytree (jit and vmap them at
the top). Master actions are stored as the pair (a_cont (C,), a_disc ()) of its mode
(`optdrive.options.modes`); `agents.registry` says which learner drives which mode.
Gradient steps take the step index `step` as an unbatched scalar: the stride conditions
(`step % stride == 0`) then stay real branches under a vmap over seeds.
"""

from __future__ import annotations

from typing import Any

import jax
import jax.numpy as jnp
import optax
from flax import struct

from optdrive.agents.config import AgentConfig
from optdrive.agents.networks import init_twins
from optdrive.agents.targets import masked_argmax
from optdrive.options.hierarchy import HierState
from optdrive.options.modes import Mode, get_mode


@struct.dataclass
class LearnerState:
    critic: Any  # twin parameter sets, a pair
    critic_target: Any
    critic_opt: Any
    actor: Any  # {} for the DQN learners
    actor_target: Any
    actor_opt: Any


def first_twin(params):
    """Parameters of twin 1 out of a pair."""
    return params[0]


def polyak(target, online, tau):
    """tau * online + (1 - tau) * target, leafwise."""
    return optax.incremental_update(online, target, tau)


def adam_step(tx: optax.GradientTransformation, params, grads, opt_state):
    updates, opt_state = tx.update(grads, opt_state, params)
    return optax.apply_updates(params, updates), opt_state


def every(step, stride: int, fn, operand):
    """fn(operand) where step % stride == 0, else operand: decided at trace time when step
    is a Python int (the training loop unrolls a stride period), else a real branch (step
    unbatched)."""
    if stride == 1:
        return fn(operand)
    if isinstance(step, int):
        return fn(operand) if step % stride == 0 else operand
    return jax.lax.cond(step % stride == 0, fn, lambda x: x, operand)


def epsilon_greedy(u_pick, u_coin, q, mask, eps):
    """Index (...,) of the best open choice of q (..., n), or where the coin u_coin (...,)
    falls below eps a uniformly random open one (mask (..., n) bool): the open choice of
    the largest of the iid uniforms u_pick (..., n)."""
    return jnp.where(u_coin < eps, masked_argmax(u_pick, mask), masked_argmax(q, mask))


def truncated_gaussian(u, mu, sigma):
    """N(mu, sigma^2) truncated to [-1, 1] (elementwise), by inverting its CDF at the
    uniforms u in (0, 1) shaped like mu (as `jax.random.truncated_normal` does); mu itself
    if sigma = 0."""
    s = jnp.maximum(sigma, 1e-6)
    lo, hi = (-1.0 - mu) / s, (1.0 - mu) / s
    r2 = jnp.sqrt(2.0).astype(mu.dtype)
    a, b = jax.lax.erf(lo / r2), jax.lax.erf(hi / r2)
    z = jnp.clip(r2 * jax.lax.erf_inv(a + (b - a) * u), lo, hi)
    return jnp.where(sigma > 0, jnp.clip(mu + s * z, -1.0, 1.0), mu)


def smoothed_target_action(normal, mu_next, cfg: AgentConfig):
    """TD3 target policy smoothing: clip(mu'(s') + clip(sigma_c z, -c, c), -1, 1) for
    standard-normal draws z = `normal` shaped like mu_next."""
    noise = jnp.clip(cfg.target_noise * normal, -cfg.target_noise_clip, cfg.target_noise_clip)
    return jnp.clip(mu_next + noise, -1.0, 1.0)


def twin_mse(q, y):
    """Sum over the twins of their mean squared TD errors: q (2, B), y (B,) -> ()."""
    return jnp.sum(jnp.mean((q - y[None]) ** 2, axis=-1))


class Learner:
    """Interface of the learners (see td3, options_dqn, pdqn): one learner drives one mode."""

    def __init__(self, mode: Mode | str, cfg: AgentConfig, obs_size: int):
        self.mode = get_mode(mode)
        self.cont_dim = self.mode.cont_dim  # C
        self.n_choices = self.mode.n_choices  # size of the action mask
        self.cfg, self.obs_size = cfg, obs_size
        self.tx_critic = optax.adam(cfg.lr_critic)
        self.tx_actor = optax.adam(cfg.lr_actor)

    # -- to implement ---------------------------------------------------------------------
    def init(self, key) -> LearnerState:
        raise NotImplementedError

    def act_from_noise(self, ls: LearnerState, obs, mask, u, eps, sigma):
        """Behaviour policy: (a_cont (C,), a_disc ()) for one observation (O,), given its
        uniform draws u (W,) from `act_noise`."""
        raise NotImplementedError

    def update_from_noise(self, ls: LearnerState, batch: dict, noise, step):
        """One gradient step on a batch (leading axis B) given its random draws (from
        `update_noise`): (state, metrics dict)."""
        raise NotImplementedError

    def update_noise(self, key, lead: tuple, batch_size: int):
        """The random draws of len(lead) gradient steps (leaves lead + (B, ...)). Drawn
        for a whole episode at once: one RNG call instead of one per step (each threefry
        call is a loop of its own on CPU)."""
        if self.cont_dim == 0:
            return {}
        return {"target": jax.random.normal(key, (*lead, batch_size, self.cont_dim))}

    @property
    def noise_width(self) -> int:
        """W = C + n + 1: the behaviour policy's uniforms per step (`act_noise`)."""
        return self.cont_dim + self.n_choices + 1

    def act_noise(self, key, lead: tuple = ()):
        """The behaviour policy's draws for len(lead) steps: uniforms (*lead, W) in (0, 1):
        C for the continuous part (Gaussian or, in the warm-up, uniform), n to pick among
        the open choices, 1 for the epsilon coin. The training loop draws a whole
        episode's at once: one RNG call instead of several per step."""
        tiny = jnp.finfo(jnp.float32).tiny
        return jax.random.uniform(key, (*lead, self.noise_width), minval=tiny, maxval=1.0)

    def split_noise(self, u):
        """(u_cont (..., C), u_pick (..., n), u_coin (...,)) out of `act_noise` draws."""
        c, n = self.cont_dim, self.n_choices
        return u[..., :c], u[..., c : c + n], u[..., c + n]

    def act(self, ls: LearnerState, obs, mask, key, eps, sigma):
        """Behaviour policy with its draws taken from `key`."""
        return self.act_from_noise(ls, obs, mask, self.act_noise(key), eps, sigma)

    def update(self, ls: LearnerState, batch: dict, key, step):
        """One gradient step on a batch with its draws taken from `key`."""
        n = jax.tree_util.tree_leaves(batch)[0].shape[0]
        return self.update_from_noise(ls, batch, self.update_noise(key, (), n), step)

    # -- shared ---------------------------------------------------------------------------
    def init_actor_critic(self, key) -> LearnerState:
        """Twin critics on (obs, continuous action), the actor, target copies of both and
        their optimisers: the initial state of the actor-critic learners (STD3, P-DQN)."""
        k_c, k_a = jax.random.split(key)
        o, a = jnp.zeros(self.obs_size), jnp.zeros(self.cont_dim)
        critic = init_twins(self.critic, k_c, o, a)
        actor = self.actor.init(k_a, o)
        return LearnerState(
            critic, critic, self.tx_critic.init(critic), actor, actor, self.tx_actor.init(actor)
        )

    def actor_on_obs_and_next(self, actor, b):
        """mu(s), mu(s') (B, C) of the online actor for the batch b, in one pass over the
        2B stacked rows: the actor's narrow layers run faster on twice the rows, and the
        weight gradient of both terms is one product instead of two summed. The same values
        as two passes, up to rounding."""
        n = b["obs"].shape[0]
        mu = self.actor.apply(actor, jnp.concatenate([b["obs"], b["next_obs"]], axis=0))
        return mu[:n], mu[n:]

    def delayed_actor_and_targets(self, ls: LearnerState, critic, critic_opt, b, step):
        """After the critic step (STD3, P-DQN): the actor step on `self.actor_loss` with
        the updated critic every actor_stride steps (actor_loss NaN otherwise), then the
        Polyak averaging of critic and actor targets every target_stride steps.
        Returns (new state, actor loss)."""
        cfg = self.cfg

        def actor_step(x):
            actor, opt, _ = x
            la, ga = jax.value_and_grad(self.actor_loss)(actor, critic, b)
            return (*adam_step(self.tx_actor, actor, ga, opt), la)

        nan = jnp.full((), jnp.nan)
        actor, actor_opt, la = every(
            step, cfg.actor_stride, actor_step, (ls.actor, ls.actor_opt, nan)
        )

        def target_step(t):
            return polyak(t[0], critic, cfg.tau), polyak(t[1], actor, cfg.tau)

        c_t, a_t = every(step, cfg.target_stride, target_step, (ls.critic_target, ls.actor_target))
        return LearnerState(critic, c_t, critic_opt, actor, a_t, actor_opt), la

    def choice_values(self, ls: LearnerState, obs):
        """q_1(s, .) (n,) of twin 1 for every master choice, the continuous part (if any)
        at the actor's mu(s): the values the greedy policy compares (diagnostics)."""
        raise NotImplementedError

    def greedy(self, ls: LearnerState, obs, mask):
        """The greedy master policy (eps = sigma = 0: no draws needed)."""
        u = jnp.full(self.noise_width, 0.5, jnp.float32)
        return self.act_from_noise(ls, obs, mask, u, 0.0, 0.0)

    def random_from_noise(self, u, mask):
        """Uniform master action (a_cont (C,), a_disc ()) over [-1, 1]^C and the open
        choices of mask (n,), from `act_noise` draws u (W,)."""
        u_cont, u_pick, _ = self.split_noise(u)
        return 2.0 * u_cont - 1.0, masked_argmax(u_pick, mask)

    def random_action(self, key, mask):
        return self.random_from_noise(self.act_noise(key), mask)

    def master(self, a_cont, a_disc):
        """Stored pair -> the master action of HierarchicalEnv in this learner's mode."""
        return self.mode.master(a_cont, a_disc)

    def lateral_available(self, hs: HierState):
        """The transition's "avail" entry in state hs: (n,) bool. Only P-DQN's actor loss
        reads it (the lateral options available in s, O_av_d(s)); zeros elsewhere."""
        return jnp.zeros(self.n_choices, bool)

    def example_transition(self) -> dict:
        """One transition as the replay buffer stores it (shapes and dtypes)."""
        o, n = jnp.zeros(self.obs_size, jnp.float32), self.n_choices
        return {
            "obs": o,
            "a_cont": jnp.zeros(self.cont_dim, jnp.float32),
            "a_disc": jnp.zeros((), jnp.int32),
            "reward": jnp.zeros((), jnp.float32),
            "next_obs": o,
            "terminated": jnp.zeros((), bool),
            "next_mask": jnp.zeros(n, bool),  # open choices in s' given the options of s
            "avail": jnp.zeros(n, bool),  # lateral options available (initiation) in s
        }
