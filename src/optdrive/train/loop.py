"""`make_train(config) -> train(key)`: the paper's training loop as compiled JAX programs.

One episode is one jitted call, vmapped over the R seeds:
  1. a `lax.scan` over T environment steps: the behaviour policy (uniformly random open
     choices during the warm-up, then epsilon-greedy / truncated Gaussian) acts through
     the hierarchy, and the transitions go to each seed's replay buffer;
  2. as many gradient steps (none before the warm-up has passed), their random draws made
     up front and their stride conditions static within unrolled stride periods
     (`Trainer._updates`).
Evaluation (E greedy episodes per seed, vmapped) is a second jitted program. The Python
outer loop over episodes only dispatches, logs and checkpoints (see `train.run`).
Step counters are unbatched scalars, so the warm-up condition (and the stride conditions
outside whole periods) are real branches, not selects. A seed whose ego collides is reset
in place (a branch taken only when some seed collided: with the safety layer, never so far).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct

from optdrive import runtime
from optdrive.agents import replay
from optdrive.agents.base import LearnerState
from optdrive.agents.codec import Codec
from optdrive.agents.config import exploration
from optdrive.agents.registry import make_learner
from optdrive.options.core import LL, LR
from optdrive.options.hierarchy import HierarchicalEnv
from optdrive.rollout.metrics import lane_change_steps
from optdrive.sim.config import EnvParams
from optdrive.sim.env import Env, select_tree
from optdrive.train.config import TrainConfig
from optdrive.train.evaluate import make_evaluator
from optdrive.train.progress import TrainProgress


@struct.dataclass
class SeedState:
    """Everything one seed carries from episode to episode (leading axis R when stacked)."""

    learner: LearnerState
    buffer: replay.Replay
    key: jax.Array


@struct.dataclass
class TrainState:
    seeds: SeedState  # leaves (R, ...)
    env_steps: jnp.ndarray  # () int32 environment steps done per seed
    grad_steps: jnp.ndarray  # () int32 gradient steps done per seed
    episode: jnp.ndarray  # () int32 episodes done


def _unalias(tree):
    """`tree` with leaves that share a buffer copied: XLA may return one buffer for equal
    outputs (targets = online at init, zero buffers), and a donated state must not."""
    seen = set()

    def fresh(x):
        ptr = x.unsafe_buffer_pointer()
        if ptr in seen:
            return jnp.array(x, copy=True)
        seen.add(ptr)
        return x

    return jax.tree_util.tree_map(fresh, tree)


METRIC_KEYS = ("critic_loss", "q_mean", "actor_loss")
LANE_CHANGE_KEYS = ("lc_started_explore", "lc_started_greedy", "lc_completed")


class Trainer:
    """The compiled pieces of one training configuration; `trainer(key)` trains."""

    def __init__(self, config: TrainConfig):
        self.config = c = config
        self.env = Env(c.sim_config(), self.env_params())
        self.params = self.env.default_params
        self.henv = HierarchicalEnv(self.env, c.setup)
        self.learner = make_learner(c.setup, c.agent, self.env.obs_size)
        self.codec = Codec(self.learner.example_transition())
        self.evaluator = make_evaluator(self.henv, self.learner, c.eval_len, c.eval_episodes)
        self.episode = jax.jit(self._episode, donate_argnums=0)
        self.evaluate = jax.jit(self._evaluate, static_argnames="policy")

    def env_params(self) -> EnvParams:
        return self.config.env_params()

    # -- state ----------------------------------------------------------------------------
    def _init(self, key) -> TrainState:
        idx = self.config.first_seed + jnp.arange(self.config.seeds)
        keys = jax.vmap(lambda i: jax.random.fold_in(key, i))(idx)

        def one(k):
            k_learner, k_run = jax.random.split(k)
            buf = replay.init(self.codec.example_rows(), self.config.buffer_size)
            return SeedState(self.learner.init(k_learner), buf, k_run)

        zero = jnp.zeros((), jnp.int32)
        return TrainState(jax.vmap(one)(keys), zero, zero, zero)

    def init(self, key) -> TrainState:
        """Fresh state of all R seeds; seed i starts from fold_in(key, first_seed + i)."""
        return _unalias(jax.jit(self._init)(key))

    def state_shape(self, key) -> TrainState:
        """The abstract state (shapes and dtypes, no memory): a template for loading."""
        return jax.eval_shape(self._init, key)

    def eval_key(self, key, index):
        """Key of the evaluation after `index` episodes: the same episodes for every seed."""
        return jax.random.fold_in(jax.random.fold_in(key, 2**31 - 1), index)

    # -- one episode ----------------------------------------------------------------------
    def _episode(self, ts: TrainState):
        c, he, learner, params = self.config, self.henv, self.learner, self.params
        T, warmup = c.episode_steps, c.warmup_steps
        split5 = jax.vmap(lambda k: jax.random.split(k, 5))(ts.seeds.key)  # (R, 5, 2)
        k_next, k_reset, k_env, k_upd, k_act = (split5[:, i] for i in range(5))
        obs, hs = jax.vmap(he.reset, (0, None))(k_reset, params)
        step_keys = jax.vmap(lambda k: jax.random.split(k, T))(k_env).swapaxes(0, 1)
        # the behaviour policy's draws of the whole episode, (T, R, W): one RNG call
        act_u = jax.vmap(lambda k: learner.act_noise(k, (T,)))(k_act).swapaxes(0, 1)
        ls = ts.seeds.learner

        def act_and_step(g, obs, hs, ls, key, u):
            mask = he.action_mask(hs)
            eps, sigma = exploration(c.agent, g - warmup)
            a = jax.lax.cond(
                g < warmup,
                lambda: learner.random_from_noise(u, mask),
                lambda: learner.act_from_noise(ls, obs, mask, u, eps, sigma),
            )
            obs2, hs2, r, term, _, info = he.step_env(key, hs, learner.master(*a), params)
            trans = {
                "obs": obs,
                "a_cont": a[0],
                "a_disc": a[1],
                "reward": he.mode.learner_reward(r, info),
                "next_obs": obs2,
                "terminated": term,
                "next_mask": info["action_mask"],
                "avail": learner.lateral_available(hs),
            }
            # lane changes started (a lane-change option newly active with its target in
            # another lane, not the brief re-centring ones), by an exploring or a greedy
            # choice (the epsilon coin; the warm-up explores); completed ones are counted
            # after the scan from d, by the one definition (rollout.metrics)
            lat_prev, lat = hs.active[1], info["active_options"][1]
            is_lc = (lat == LL) | (lat == LR)
            renewed = (lat_prev < 0) | hs.status.terminates[jnp.maximum(lat_prev, 0)]
            far = jnp.abs(hs.status.d_t[lat] - hs.sim.d[0]) > 0.5 * he.env.road.lane_width
            started = is_lc & renewed & far
            explored = (g < warmup) | (learner.split_noise(u)[2] < eps)
            stats = {
                "reward": r,
                "collision": term,
                "speed": hs2.sim.v[0],
                "d": hs2.sim.d[0],
                "lc_started_explore": started & explored,
                "lc_started_greedy": started & ~explored,
            }
            return obs2, hs2, trans, stats

        def env_body(carry, xs):
            obs, hs = carry
            t, keys, u = xs
            g = ts.env_steps + t
            obs2, hs2, trans, stats = jax.vmap(act_and_step, (None, 0, 0, 0, 0, 0))(
                g, obs, hs, ls, keys, u
            )

            def reset_collided(x):
                o, h = x
                rk = jax.vmap(lambda k: jax.random.fold_in(k, 1))(keys)
                o_r, h_r = jax.vmap(he.reset, (0, None))(rk, params)
                return jax.vmap(select_tree)(trans["terminated"], (o_r, h_r), (o, h))

            carry = jax.lax.cond(
                jnp.any(trans["terminated"]), reset_collided, lambda x: x, (obs2, hs2)
            )
            return carry, (trans, stats)

        _, (trans, stats) = jax.lax.scan(env_body, (obs, hs), (jnp.arange(T), step_keys, act_u))
        trans = jax.tree_util.tree_map(lambda x: x.swapaxes(0, 1), trans)  # (R, T, ...)
        buffers = jax.vmap(replay.add)(ts.seeds.buffer, self.codec.encode(trans))

        # gradient steps: one per environment step of this episode taken after the warm-up
        n_upd = jnp.clip(ts.env_steps + T - jnp.maximum(ts.env_steps, warmup), 0, T)
        ls, sums, counts = self._updates(ls, buffers, k_upd, ts.grad_steps, n_upd)
        losses = {k: sums[k] / jnp.where(counts[k] > 0, counts[k], jnp.nan) for k in METRIC_KEYS}
        # a seed whose ego collided was reset in place: its next step begins an episode
        d, coll = stats["d"].T, stats["collision"].T  # (R, T)
        first = jnp.concatenate([jnp.ones_like(coll[:, :1]), coll[:, :-1]], axis=1)
        lc = lane_change_steps(d, jnp.ones_like(coll), first, he.env.road, he.env.config.dt)
        metrics = {
            "return": jnp.sum(stats["reward"], 0),
            "reward_mean": jnp.mean(stats["reward"], 0),
            "collisions": jnp.sum(stats["collision"], 0, dtype=jnp.int32),
            "speed_mean": jnp.mean(stats["speed"], 0),
            "lc_started_explore": jnp.sum(stats["lc_started_explore"], 0, dtype=jnp.int32),
            "lc_started_greedy": jnp.sum(stats["lc_started_greedy"], 0, dtype=jnp.int32),
            "lc_completed": jnp.sum(lc["completed"], 1, dtype=jnp.int32),
            **losses,
        }
        new = TrainState(
            SeedState(ls, buffers, k_next),
            ts.env_steps + T,
            ts.grad_steps + n_upd,
            ts.episode + 1,
        )
        return new, metrics

    def update_draws(self, buffers, key):
        """The random draws of an episode's T gradient steps per seed, from keys (R, 2):
        replay indices (R, T, B) and the learner's noise (leaves (R, T, B, ...))."""
        T, B = self.config.episode_steps, self.config.agent.batch_size
        k_idx, k_noise = jax.vmap(jax.random.split, out_axes=1)(key)
        idx = jax.vmap(lambda b, k: replay.sample_indices(b, k, (T, B)))(buffers, k_idx)
        noise = jax.vmap(lambda k: self.learner.update_noise(k, (T,), B))(k_noise)
        return idx, noise

    def _updates(self, ls, buffers, key, g0, n):
        """`n` (<= T) gradient steps of every seed from global step `g0`: (ls, metric sums,
        metric counts).

        All random draws of the episode's steps (replay indices, target noise) are made up
        front, one RNG call per seed. The steps run as a loop over whole stride periods
        (L = lcm of the actor and target strides) whose body unrolls the L steps with the
        stride conditions decided at trace time (no branch, no state copied in and out of
        one), between a prologue and an epilogue of single steps with real branches that
        align the periods to g0 + i = 0 mod L.
        """
        c, learner = self.config, self.learner
        L = math.lcm(c.agent.actor_stride, c.agent.target_stride)
        idx, noise = self.update_draws(buffers, key)

        def one_update(ls, buf, idx, noise, step):
            batch = self.codec.decode(replay.take(buf, idx))
            return learner.update_from_noise(ls, batch, noise, step)

        def step_at(i, step, carry):
            """Update i of this episode (its draws), at global step `step`."""
            ls, sums, counts = carry
            at_i = jax.tree_util.tree_map(lambda x: x[:, i], (idx, noise))
            ls, m = jax.vmap(one_update, (0, 0, 0, 0, None))(ls, buffers, *at_i, step)
            ok = {k: jnp.isfinite(v) for k, v in m.items()}  # actor_loss: NaN off-stride
            sums = {k: sums[k] + jnp.where(ok[k], m[k], 0.0) for k in METRIC_KEYS}
            counts = {k: counts[k] + ok[k] for k in METRIC_KEYS}
            return ls, sums, counts

        def single(i, carry):
            return step_at(i, g0 + i, carry)

        pre = jnp.minimum((L - g0 % L) % L, n)
        periods = (n - pre) // L

        def period(p, carry):
            i0 = pre + p * L
            for j in range(L):  # g0 + i0 + j = j mod L: static stride conditions
                carry = step_at(i0 + j, j, carry)
            return carry

        zeros = {k: jnp.zeros((c.seeds,), jnp.float32) for k in METRIC_KEYS}
        carry = jax.lax.fori_loop(0, pre, single, (ls, zeros, zeros))
        carry = jax.lax.fori_loop(0, periods, period, carry)
        return jax.lax.fori_loop(pre + periods * L, n, single, carry)

    # -- evaluation -----------------------------------------------------------------------
    def _evaluate(self, learner_states, key, policy: str = "greedy"):
        """Metrics (R, E) of E evaluation episodes per seed (the same episodes for all)."""
        return jax.vmap(lambda ls: self.evaluator(ls, key, policy))(learner_states)

    # -- the whole run (in memory) --------------------------------------------------------
    def eval_due(self, episodes_done: int) -> bool:
        c = self.config
        return episodes_done % c.eval_every == 0 or episodes_done == c.episodes

    def __call__(
        self,
        key,
        state: TrainState | None = None,
        callback: Callable[[str, TrainState, dict, Any], None] | None = None,
        progress: bool | None = None,
    ):
        """Train from `state` (or a fresh one) to `config.episodes` episodes.

        callback(kind, state, metrics, extra) is called with kind 'episode' after each
        episode and 'eval' after each evaluation (extra: the evaluation index = episodes
        done); metrics["wall_s"] is the wall-clock of that episode or evaluation.
        progress: a progress bar on stderr ("compiling…", then episodes, return,
        seed-steps/s, last evaluation); by default shown only when no callback is given
        (a callback such as `train.run.RunWriter` draws its own).
        Returns (final state, list of per-episode metrics as NumPy dicts).
        """
        if progress is None:
            progress = callback is None
        ts = self.init(key) if state is None else state
        bar = TrainProgress(self.config, int(ts.episode)) if progress else None
        history = []

        def report(kind, ts, m, n):
            if bar is not None and kind == "episode":
                bar.episode(m, n, float(m["wall_s"]))
            elif bar is not None:
                bar.evaluation(float(np.mean(m["reward_mean"])))
            if callback is not None:
                callback(kind, ts, m, n)

        try:
            if int(ts.episode) == 0 or self.eval_due(int(ts.episode)):
                self._eval_and_report(ts, key, report)  # (re)done on resume: deterministic
            while int(ts.episode) < self.config.episodes:
                t0 = time.perf_counter()
                ts, metrics = self.episode(ts)
                metrics = jax.tree_util.tree_map(np.asarray, metrics)
                metrics["wall_s"] = time.perf_counter() - t0
                history.append(metrics)
                report("episode", ts, metrics, int(ts.episode))
                if self.eval_due(int(ts.episode)):
                    self._eval_and_report(ts, key, report)
        finally:
            if bar is not None:
                bar.close()
        return ts, history

    def _eval_and_report(self, ts, key, callback):
        n = int(ts.episode)
        t0 = time.perf_counter()
        m = self.evaluate(ts.seeds.learner, self.eval_key(key, n))
        m = jax.tree_util.tree_map(np.asarray, m)
        m["wall_s"] = np.asarray(time.perf_counter() - t0)  # compilation included (first)
        callback("eval", ts, m, n)
        return m


@runtime.cache(maxsize=8)
def make_train(config: TrainConfig) -> Trainer:
    """The training program of `config`: call the result with a PRNG key to train.

    Trainers are pure (no state between calls), so equal configs share one Trainer and
    its compiled programs."""
    return Trainer(config)
