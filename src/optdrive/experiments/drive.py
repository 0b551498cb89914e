"""The tests' rollouts: a fixed policy (a selected learned master or the IDM/MOBIL ego) on
the overtaking benchmark and on random traffic at each test density.

Trajectories come from `optdrive.rollout` (one jitted program per test), as NumPy;
`optdrive.rollout.metrics` turns them into the report's numbers.
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np

from optdrive.options.hierarchy import HierarchicalEnv
from optdrive.rollout import Policy, Trajectory, rollouts
from optdrive.sim.config import SimConfig, fixed_density, sized_for
from optdrive.sim.env import Env


def scenario_env(sim: SimConfig, params, mode: str) -> HierarchicalEnv:
    return HierarchicalEnv(Env(sim, params), mode)


def density_sim(sim: SimConfig, densities) -> SimConfig:
    """`sim` with random traffic, its arrays large enough for the densest of `densities`."""
    return sized_for(dataclasses.replace(sim, scenario="random"), densities)


def _host(tr: Trajectory) -> Trajectory:
    return jax.tree_util.tree_map(np.asarray, tr)


def trace_densities(
    he: HierarchicalEnv, policy: Policy, densities, steps, episodes, key, policy_params=None,
    compiler_options: dict | None = None,
) -> Trajectory:  # fmt: skip
    """Trajectories (D, E, T) on random traffic at each density (vehicles / km / lane).

    The same E initial-state keys at every density and for every driver given `key`.
    compiler_options: XLA's, for the program (e.g. runtime.xla.COMPILE_SPEED).
    """
    dens = jnp.asarray(densities, jnp.float32)
    params = jax.vmap(fixed_density, (None, 0))(he.default_params, dens)

    def at(p, pp):
        return rollouts(he, policy, key, steps, episodes, params=p, policy_params=pp)

    fn = jax.jit(jax.vmap(at, (0, None)), compiler_options=compiler_options)
    return _host(fn(params, policy_params))


def trace_scenario(
    he: HierarchicalEnv, policy: Policy, steps, episodes, key, policy_params=None,
    keep_states: bool = False, compiler_options: dict | None = None,
) -> Trajectory:  # fmt: skip
    """Trajectories (E, T) of E episodes of the env's scenario (e.g. overtaking);
    keep_states: with every episode's states (to render one: `first_episode`);
    compiler_options: as for `trace_densities`."""

    def run(k, pp):
        return rollouts(he, policy, k, steps, episodes, policy_params=pp, keep_states=keep_states)

    return _host(jax.jit(run, compiler_options=compiler_options)(key, policy_params))


def first_episode(traj: Trajectory) -> Trajectory:
    """Episode 0 of a Trajectory (E, T): leaves (T,), states included."""
    return jax.tree_util.tree_map(lambda a: a[0], traj)


__all__ = ["density_sim", "first_episode", "scenario_env", "trace_densities", "trace_scenario"]
