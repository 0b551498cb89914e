"""Evaluation episodes of a learned (or random) master policy, vmapped over episodes.

An episode runs `steps` MDP steps from a reset, or until the ego collides (the steps
after a collision do not count). Per-episode metrics (all (E,)):
  return, reward_mean (per counted step), collisions (0 / 1), steps, speed_mean (m/s),
  right_lane_share (share of steps in lane 0), centre_offset (mean |d - lane centre|, m).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from optdrive.agents.base import Learner, LearnerState
from optdrive.options.hierarchy import HierarchicalEnv

POLICIES = ("greedy", "random")


def make_evaluator(he: HierarchicalEnv, learner: Learner, steps: int, episodes: int):
    """fn(learner_state, key, policy='greedy', params=None) -> metrics dict of (E,) arrays."""
    road = he.env.road

    def episode(ls: LearnerState, key, policy: str, params):
        k_reset, k_run = jax.random.split(key)
        obs, hs = he.reset(k_reset, params)

        def body(carry, k):
            obs, hs, alive = carry
            mask = he.action_mask(hs)
            if policy == "greedy":
                a = learner.greedy(ls, obs, mask)
            else:
                a = learner.random_action(k, mask)
            obs2, hs2, r, term, _, _ = he.step_env(k, hs, learner.master(*a), params)
            d = hs2.sim.d[0]
            lane = road.lane_of(d)
            row = {
                "reward": r,
                "speed": hs2.sim.v[0],
                "right": (lane == 0).astype(jnp.float32),
                "offset": jnp.abs(d - road.lane_center(lane)),
                "collision": term,
                "alive": alive,
            }
            return (obs2, hs2, alive & ~term), row

        _, rows = jax.lax.scan(body, (obs, hs, jnp.ones((), bool)), jax.random.split(k_run, steps))
        w = rows["alive"].astype(jnp.float32)
        n = jnp.maximum(jnp.sum(w), 1.0)

        def mean(x):
            return jnp.sum(w * x) / n

        ret = jnp.sum(w * rows["reward"])
        return {
            "return": ret,
            "reward_mean": ret / n,
            "collisions": jnp.sum(rows["alive"] & rows["collision"], dtype=jnp.int32),
            "steps": jnp.sum(rows["alive"], dtype=jnp.int32),
            "speed_mean": mean(rows["speed"]),
            "right_lane_share": mean(rows["right"]),
            "centre_offset": mean(rows["offset"]),
        }

    def evaluate(ls: LearnerState, key, policy: str = "greedy", params=None):
        if policy not in POLICIES:
            raise ValueError(f"policy={policy!r}: must be one of {POLICIES}")
        params = he.default_params if params is None else params
        keys = jax.random.split(key, episodes)
        return jax.vmap(lambda k: episode(ls, k, policy, params))(keys)

    return evaluate
