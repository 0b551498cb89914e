"""Drive a fixed policy (a trained master or the IDM/MOBIL ego) and record the ego's traces.

A driver is (HierarchicalEnv, act) with act(key, hier_state, obs, params) -> master action.
`make_tracer` runs E episodes of T steps (vmapped, one jitted program) and returns per-step
traces of the ego, all (..., E, T):
  reward, v (m/s), d (lateral position, m), gap (bumper gap to the leader in the ego's lane,
  m; d_max where there is none), lon / lat (active option ids, -1 none), alive (bool: the
  step counts; False after a collision), collision (bool).
`metrics.py` turns traces into the report's numbers.
"""

from __future__ import annotations

from collections.abc import Callable

import jax
import jax.numpy as jnp
import numpy as np

from optdrive.options.hierarchy import HierarchicalEnv
from optdrive.sim.config import SimConfig, max_vehicles_for_density
from optdrive.sim.env import Env
from optdrive.sim.idm_ego import idm_ego_action
from optdrive.sim.reward import ego_headway_gap


def learner_driver(he: HierarchicalEnv, learner, ls) -> Callable:
    """act() of a learner's greedy master policy with parameters `ls` (one seed)."""

    def act(key, hs, obs, params):
        return learner.master(*learner.greedy(ls, obs, he.action_mask(hs)))

    return act


def idm_driver(he: HierarchicalEnv) -> Callable:
    """act() of the IDM/MOBIL reference ego (needs a continuous-mode HierarchicalEnv)."""
    if he.mode != "continuous":
        raise ValueError(f"mode={he.mode!r}: the IDM/MOBIL ego drives the continuous interface")

    def act(key, hs, obs, params):
        return idm_ego_action(he.env, hs.sim, params)

    return act


def make_tracer(he: HierarchicalEnv, act: Callable, steps: int, episodes: int):
    """fn(key, params) -> traces dict of (E, T) arrays; E episodes from split(key, E)."""
    road, d_max = he.env.road, he.env.config.d_max

    def episode(key, params):
        k_reset, k_run = jax.random.split(key)
        obs, hs = he.reset(k_reset, params)

        def body(carry, k):
            obs, hs, alive = carry
            k_act, k_step = jax.random.split(k)
            a = act(k_act, hs, obs, params)
            obs2, hs2, r, term, _, info = he.step_env(k_step, hs, a, params)
            sim = hs2.sim
            row = {
                "reward": r,
                "v": sim.v[0],
                "d": sim.d[0],
                "gap": ego_headway_gap(road, sim, d_max),
                "lon": info["active_options"][0],
                "lat": info["active_options"][1],
                "alive": alive,
                "collision": term & alive,
            }
            return (obs2, hs2, alive & ~term), row

        carry = (obs, hs, jnp.ones((), bool))
        return jax.lax.scan(body, carry, jax.random.split(k_run, steps))[1]

    def run(key, params):
        return jax.vmap(episode, (0, None))(jax.random.split(key, episodes), params)

    return run


def scenario_env(sim: SimConfig, params, mode: str) -> HierarchicalEnv:
    return HierarchicalEnv(Env(sim, params), mode)


def density_sim(road: str, n_vehicles: int, densities) -> SimConfig:
    """SimConfig of random traffic large enough for the densest of `densities`."""
    base = SimConfig(road=road, n_vehicles=n_vehicles)
    need = max(max_vehicles_for_density(base, float(x)) for x in densities)
    return SimConfig(road=road, n_vehicles=max(n_vehicles, need), scenario="random")


def trace_densities(he: HierarchicalEnv, act, densities, steps, episodes, key) -> dict:
    """Traces (D, E, T) on random traffic at each density (vehicles / km / lane).

    The same E initial-state keys at every density and for every driver given `key`.
    """
    base = he.default_params
    dens = jnp.asarray(densities, jnp.float32)
    params = jax.vmap(lambda x: base.replace(density_min=x, density_max=x))(dens)
    tracer = make_tracer(he, act, steps, episodes)
    fn = jax.jit(jax.vmap(tracer, (None, 0)))
    return jax.tree_util.tree_map(np.asarray, fn(key, params))


def trace_scenario(he: HierarchicalEnv, act, steps, episodes, key) -> dict:
    """Traces (E, T) of E episodes of the env's scenario (e.g. overtaking)."""
    fn = jax.jit(make_tracer(he, act, steps, episodes))
    return jax.tree_util.tree_map(np.asarray, fn(key, he.default_params))


__all__ = [
    "density_sim",
    "idm_driver",
    "learner_driver",
    "make_tracer",
    "scenario_env",
    "trace_densities",
    "trace_scenario",
]
