"""Roll the ego out under a fixed policy (jitted lax.scan), summarise it, render it.

    states, rewards, infos = rollout(env, "idm", 300, jax.random.key(0))
    print(episode_metrics(env, states, rewards, infos))
    render_rollout(env, states, rewards, None, "idm.gif", infos=infos)

One episode: the rollout does not auto-reset. After the step that ends the episode
(collision or truncation) the state is frozen, the reward is 0 and infos["active"] is
False; metrics and videos use the active steps only.
"""

from __future__ import annotations

import threading
from collections.abc import Callable

import jax
import jax.numpy as jnp
import numpy as np

from optdrive.sim.env import select_tree
from optdrive.sim.idm_ego import idm_ego_action
from optdrive.viz.render import render_frame
from optdrive.viz.video import check_video_path, write_video

__all__ = ["POLICIES", "episode_metrics", "render_rollout", "rollout", "rollout_master"]


def _idm(env, key, state, params):
    return idm_ego_action(env, state, params)


def _random(env, key, state, params):
    return jax.random.uniform(key, (2,), jnp.float32, minval=-1.0, maxval=1.0)


def _zero(env, key, state, params):
    return jnp.zeros(2, jnp.float32)


POLICIES: dict[str, Callable] = {"idm": _idm, "random": _random, "zero": _zero}
"""Ego policies by name: (env, key, state, params) -> normalised action (2,)."""

_ROLLOUTS: dict[tuple, Callable] = {}
_LOCK = threading.Lock()


def _rollout_fn(env, policy: str, steps: int, mode: str = "continuous"):
    cache_key = (type(env), env.config, policy, steps, mode)
    with _LOCK:
        fn = _ROLLOUTS.get(cache_key)
        if fn is not None:
            return fn
        if mode == "continuous":
            driver, act = env, POLICIES[policy]
        else:  # a uniformly random master over the open choices of that hierarchy
            from optdrive.options.hierarchy import HierarchicalEnv, random_master

            driver = HierarchicalEnv(env, mode)

            def act(env, key, hs, params):
                return random_master(mode, key, driver.action_mask(hs))

        def run(key, params):
            k_reset, k_loop = jax.random.split(key)
            _, state0 = driver.reset(k_reset, params)

            def body(carry, k):
                state, done = carry
                k_act, k_step = jax.random.split(k)
                action = act(env, k_act, state, params)
                _, new, r, term, trunc, info = driver.step_env(k_step, state, action, params)
                new = select_tree(done, state, new)
                active = ~done
                info = {
                    **info,
                    "action": action,
                    "active": active,
                    "terminated": term & active,
                    "truncated": trunc & active,
                }
                r = jnp.where(done, 0.0, r)
                return (new, done | term | trunc), (new, r, info)

            keys = jax.random.split(k_loop, steps)
            _, (states, rewards, infos) = jax.lax.scan(body, (state0, jnp.zeros((), bool)), keys)
            if mode != "continuous":
                states = states.sim
                infos.pop("action")  # a tuple in the hybrid mode; the references are in dv, dd
            return states, rewards, infos

        fn = jax.jit(run)
        _ROLLOUTS[cache_key] = fn
        return fn


def rollout(env, policy: str, steps: int, key, params=None, mode: str = "continuous"):
    """Run one episode of at most `steps` steps with the ego under `policy`.

    Args:
        env: an optdrive Env.
        policy: "idm" (the IDM/MOBIL ego), "random" (uniform in [-1, 1]^2) or "zero"
            (action 0: keep speed and offset, clipped into the safety bounds).
        steps: number of steps scanned (static: one compile per value).
        key: a JAX PRNG key (or an int seed); it draws the initial state and the actions.
        params: EnvParams; env.default_params if None.
        mode: "continuous" (default), or a hierarchy ("options", "combined", "hybrid")
            driven by a uniformly random master over the open choices (policy "random").

    Returns:
        (states, rewards, infos): the SimState after each step with a leading time axis
        (steps, ...), rewards (steps,), infos: the step info dict stacked over time plus
        "action" (steps, 2), "active", "terminated", "truncated" (steps,) bool.
    """
    if policy not in POLICIES:
        raise ValueError(f"policy={policy!r}: must be one of {sorted(POLICIES)}")
    if mode not in ("continuous", "options", "combined", "hybrid"):
        raise ValueError(f"mode={mode!r}: must be continuous, options, combined or hybrid")
    if mode != "continuous" and policy != "random":
        raise ValueError(f"policy={policy!r}: mode={mode!r} takes a random master ('random')")
    if isinstance(steps, bool) or not isinstance(steps, int | np.integer) or steps < 1:
        raise ValueError(f"steps={steps!r}: must be an int >= 1")
    if isinstance(key, int | np.integer):
        key = jax.random.key(int(key))
    params = env.default_params if params is None else params
    return _rollout_fn(env, policy, int(steps), mode)(key, params)


def rollout_master(henv, act: Callable, steps: int, key, params=None):
    """One episode of a hierarchy `henv` (options.HierarchicalEnv) under a master policy.

    act(key, hier_state, obs) -> master action (e.g. a trained learner's greedy choice).
    Returns (states, rewards, infos) as `rollout` does (states: the SimStates).
    """
    if isinstance(steps, bool) or not isinstance(steps, int | np.integer) or steps < 1:
        raise ValueError(f"steps={steps!r}: must be an int >= 1")
    params = henv.default_params if params is None else params

    def run(key, params):
        k_reset, k_loop = jax.random.split(key)
        obs0, hs0 = henv.reset(k_reset, params)

        def body(carry, k):
            obs, hs, done = carry
            k_act, k_step = jax.random.split(k)
            action = act(k_act, hs, obs)
            obs2, new, r, term, trunc, info = henv.step_env(k_step, hs, action, params)
            new = select_tree(done, hs, new)
            obs2 = jnp.where(done, obs, obs2)
            active = ~done
            info = {**info, "active": active, "terminated": term & active}
            info["truncated"] = trunc & active
            r = jnp.where(done, 0.0, r)
            return (obs2, new, done | term | trunc), (new.sim, r, info)

        carry = (obs0, hs0, jnp.zeros((), bool))
        _, out = jax.lax.scan(body, carry, jax.random.split(k_loop, steps))
        return out

    return jax.jit(run)(key, params)


def _active_mask(states, infos) -> np.ndarray:
    if infos is not None and "active" in infos:
        return np.asarray(infos["active"], bool)
    t = np.asarray(states.t)  # frozen after the episode ends
    return np.concatenate([[True], np.diff(t) > 0]) if t.size else np.zeros(0, bool)


def episode_metrics(env, states, rewards, infos=None) -> dict[str, float]:
    """Summary of one rollout as plain floats (active steps only).

    Keys: steps, return, mean_reward, mean_speed (m/s), distance (m), ego_collision
    (1.0 or 0.0), other_collisions (count), lane_changes (changes of the ego's lane index
    between consecutive steps), mean_abs_center_offset (m, |d - lane centre|),
    lane_share_<i> (share of steps in lane i, lane 0 rightmost), invalid_actions.
    """
    states, rewards, infos = jax.device_get((states, rewards, infos))
    active = _active_mask(states, infos)
    n = int(active.sum())
    road = env.road
    rewards = np.asarray(rewards, np.float64)[active]
    v = np.asarray(states.v)[active, 0].astype(np.float64)
    d = np.asarray(states.d)[active, 0].astype(np.float64)
    lane = np.clip(np.floor(d / road.lane_width), 0, road.n_lanes - 1).astype(int)
    offset = np.abs((lane + 0.5) * road.lane_width - d)
    out = {
        "steps": float(n),
        "return": float(rewards.sum()),
        "mean_reward": float(rewards.mean()) if n else 0.0,
        "mean_speed": float(v.mean()) if n else 0.0,
        "distance": float(v.sum() * env.config.dt),
        "ego_collision": float(np.asarray(states.ego_collided)[active].any()),
        "other_collisions": float(np.asarray(states.other_collisions)[active][-1]) if n else 0.0,
        "lane_changes": float(np.count_nonzero(np.diff(lane))),
        "mean_abs_center_offset": float(offset.mean()) if n else 0.0,
    }
    for i in range(road.n_lanes):
        out[f"lane_share_{i}"] = float((lane == i).mean()) if n else 0.0
    if infos is not None and "invalid_action" in infos:
        out["invalid_actions"] = float(np.asarray(infos["invalid_action"])[active].sum())
    return out


def _option_text(infos, i) -> str | None:
    """'options: vel_up / lane_left (ended: target_reached)' for step i, if options ran."""
    if infos is None or "active_options" not in infos or "termination_reason" not in infos:
        return None  # no options (the continuous interface)
    from optdrive.options.core import OPTION_NAMES, REASON_NAMES

    lon, lat = (int(x) for x in np.asarray(infos["active_options"])[i])
    names = [OPTION_NAMES[o] if o >= 0 else "-" for o in (lon, lat)]
    text = names[0] if lon == lat else f"{names[0]} / {names[1]}"
    why = [REASON_NAMES[int(r)] for r in np.asarray(infos["termination_reason"])[i] if r > 1]
    return f"option: {text}" + (f"  (ended: {', '.join(why)})" if why else "")


def render_rollout(
    env,
    states,
    rewards,
    params,
    out_path,
    every: int = 1,
    *,
    infos=None,
    fps: float | None = None,
    width_m: float = 120.0,
    size: tuple[int, int] = (640, 320),
):
    """Render every `every`-th active state of a rollout and write a GIF or MP4.

    fps defaults to real time, 1 / (dt * every). Frames are streamed to the writer.
    Returns the path written.
    """
    if isinstance(every, bool) or not isinstance(every, int | np.integer) or every < 1:
        raise ValueError(f"every={every!r}: must be an int >= 1")
    out_path = check_video_path(out_path)  # fail before rendering
    params = env.default_params if params is None else params
    states, rewards, infos = jax.device_get((states, rewards, infos))
    idx = np.flatnonzero(_active_mask(states, infos))[::every]
    if idx.size == 0:
        raise ValueError("states: the rollout has no active steps to render")
    rewards = np.asarray(rewards)
    if fps is None:
        fps = 1.0 / (env.config.dt * every)

    def frames():
        for i in idx:
            state = jax.tree_util.tree_map(lambda a, i=i: a[i], states)
            yield render_frame(
                env,
                state,
                params,
                width_m=width_m,
                size=size,
                info={"reward": float(rewards[i]), "text": _option_text(infos, i)},
            )

    return write_video(frames(), out_path, fps=fps)
