"""The one rollout loop: a policy drives a `HierarchicalEnv` for T steps in a `lax.scan`.

    traj = rollout(he, policy, key, steps)                       # one episode, (T,) leaves
    traj = rollouts(he, policy, key, steps, episodes=10)         # (E, T), vmapped
    metrics.episode_metrics(traj, he.env.road, he.env.config.dt, he.env.config.d_max)

Pure functions: jit them at the top (the policy and the mode are static). Keys: an
episode's key splits into (reset, steps); each step's key into (policy, env, reset).

Without autoreset a rollout is one episode: after the step that ends it (ego collision or
truncation) the state is frozen and `alive` is False. With autoreset the env resets where
an episode ends (`HierarchicalEnv.step`), every step counts and `first` marks where a new
episode begins (long runs with flat memory: the benchmarks).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import jax
import jax.numpy as jnp
from flax import struct

from optdrive.options.hierarchy import HierarchicalEnv
from optdrive.options.modes import get_mode
from optdrive.rollout.policy import Policy
from optdrive.sim.env import select_tree
from optdrive.sim.reward import ego_headway_gap, right_lane_open
from optdrive.sim.state import SimState

BOUND_TOL = 1e-4
"""A low-level reference farther than this outside the safety bounds is a violation."""


@struct.dataclass
class Trajectory:
    """The ego's trace, one entry per step (after it), leaves (..., T).

    reward (1/step); alive: the step counts (the episode had not ended before it);
    first: the step begins an episode (t = 0, or after a reset); collision: the ego
    collided (counted steps only); terminated, truncated: the episode ended here (counted);
    v (m/s), d (lateral offset, m), gap (bumper gap to the leader overlapping the ego
    laterally, m; d_max where there is none); right_open: the lane to the ego's right is
    open (sim.reward.right_lane_open; the keep-right rule's input); lon, lat: the active
    option ids (-1: none); reasons (..., T, 2): why the options active before the step
    ended (options.core REASON_NAMES; 0: they continue; always 0 in the continuous
    mode); overridden: the master's choice was not open; violation: the reference left
    the safety bounds (by more than BOUND_TOL); other_collisions: new collisions between
    other vehicles; states: the SimState after each step (keep_states=True), else None;
    probe: what `probe(state, params)` read in the state each step acted in, else None.
    """

    reward: jnp.ndarray
    alive: jnp.ndarray
    first: jnp.ndarray
    collision: jnp.ndarray
    terminated: jnp.ndarray
    truncated: jnp.ndarray
    v: jnp.ndarray
    d: jnp.ndarray
    gap: jnp.ndarray
    right_open: jnp.ndarray
    lon: jnp.ndarray
    lat: jnp.ndarray
    reasons: jnp.ndarray
    overridden: jnp.ndarray
    violation: jnp.ndarray
    other_collisions: jnp.ndarray
    states: SimState | None = None
    probe: Any = None

    def traces(self) -> dict:
        """The per-step traces as a dict (no states): what a test file stores."""
        return {k: v for k, v in vars(self).items() if k not in ("states", "probe")}

    @classmethod
    def from_traces(cls, traces: dict) -> Trajectory:
        """A Trajectory of stored traces; a ValueError names any that is missing."""
        names = [k for k in cls.__dataclass_fields__ if k not in ("states", "probe")]
        missing = [k for k in names if k not in traces]
        if missing:
            raise ValueError(f"traces: missing {missing} (written by an older optdrive?)")
        return cls(**{k: traces[k] for k in names})


def bound_violation(info) -> jnp.ndarray:
    """Trajectory.violation of a step's info (dv, dd, bounds): the reference the step
    applied left its bounds by more than BOUND_TOL (jnp or NumPy info, any leading axes)."""
    b = jnp.moveaxis(jnp.asarray(info["bounds"]), -1, 0)
    return (
        (info["dv"] < b[0] - BOUND_TOL)
        | (info["dv"] > b[1] + BOUND_TOL)
        | (info["dd"] < b[2] - BOUND_TOL)
        | (info["dd"] > b[3] + BOUND_TOL)
    )


def rollout(
    he: HierarchicalEnv,
    policy: Policy,
    key,
    steps: int,
    *,
    params=None,
    policy_params=None,
    autoreset: bool = False,
    keep_states: bool = False,
    probe: Callable | None = None,
) -> Trajectory:
    """One rollout of `steps` steps (static) of `policy` on `he` from split(key)'s reset.

    params: EnvParams (he.default_params if None); policy_params: the policy's own
    parameters; probe(hier_state, params) -> pytree: recorded in every state the policy
    acts in (diagnostics). Returns a Trajectory with leaves (T,).
    """
    if get_mode(policy.mode) != he.mode:
        raise ValueError(
            f"policy drives mode={get_mode(policy.mode).name!r}, the env mode={he.mode.name!r}"
        )
    params = he.default_params if params is None else params
    road, d_max = he.env.road, he.env.config.d_max
    k_reset, k_run = jax.random.split(key)
    obs, hs = he.reset(k_reset, params)

    def body(carry, k):
        obs, hs, ended, first = carry
        k_act, k_step, k_reset = jax.random.split(k, 3)
        a = policy.act(k_act, hs, obs, policy_params, params)
        obs2, hs2, r, term, trunc, info = he.step_env(k_step, hs, a, params)
        sim = hs2.sim  # the step's outcome (before any reset)
        done = term | trunc
        if autoreset:
            alive = jnp.ones((), bool)
            obs_r, hs_r = he.reset(k_reset, params)
            nxt = (jnp.where(done, obs_r, obs2), select_tree(done, hs_r, hs2), ended, done)
        else:
            alive = ~ended
            frozen = (jnp.where(ended, obs, obs2), select_tree(ended, hs, hs2))
            sim = select_tree(ended, hs.sim, sim)
            nxt = (*frozen, ended | done, jnp.zeros((), bool))
        row = Trajectory(
            reward=jnp.where(alive, r, 0.0),
            alive=alive,
            first=first,
            collision=info["collision"] & alive,
            terminated=term & alive,
            truncated=trunc & alive,
            v=sim.v[0],
            d=sim.d[0],
            gap=ego_headway_gap(road, sim, d_max),
            right_open=right_lane_open(road, params, sim),
            lon=info["active_options"][0],
            lat=info["active_options"][1],
            reasons=info.get("termination_reason", jnp.zeros(2, jnp.int32)),
            overridden=info["option_overridden"] & alive,
            violation=bound_violation(info) & alive,
            other_collisions=jnp.where(alive, info["other_collisions"], 0),
            states=sim if keep_states else None,
            probe=None if probe is None else probe(hs, params),
        )
        return nxt, row

    carry = (obs, hs, jnp.zeros((), bool), jnp.ones((), bool))
    return jax.lax.scan(body, carry, jax.random.split(k_run, steps))[1]


def reset_keys(key, episodes: int) -> jnp.ndarray:
    """The reset keys (E, 2) of the episodes of `rollouts(..., key, steps, E)`: episode e
    starts from env.reset(reset_keys(key, E)[e]). Another driver of the same episodes (a
    Gymnasium vector env, reset(options={"reset_keys": ...})) starts from these."""
    return jax.vmap(lambda k: jax.random.split(k)[0])(jax.random.split(key, episodes))


def rollouts(he, policy, key, steps: int, episodes: int, **kw) -> Trajectory:
    """`episodes` rollouts (vmapped) from split(key, episodes): leaves (E, T).

    Keyword arguments as for `rollout`; params and policy_params are shared by all."""
    keys = jax.random.split(key, episodes)
    return jax.vmap(lambda k: rollout(he, policy, k, steps, **kw))(keys)
