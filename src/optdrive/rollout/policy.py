"""Policies: what drives the ego through a `HierarchicalEnv` in a rollout.

A policy is any object with a `mode` (the action interface it drives, a key of
`options.modes.MODES`) and a pure method

    act(key, state: HierState, obs (O,), params, env_params) -> master action of that mode

`params` are the policy's own parameters (a learner's network weights: a pytree that can
be vmapped over seeds; None for the fixed drivers), `env_params` the episode's EnvParams
(the IDM/MOBIL ego drives by its speed limit and traffic model). The open choices are in
`state.mask`. Learned policies live with their learners (`agents.policy.GreedyPolicy`).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Protocol

import jax.numpy as jnp

from optdrive.options.hierarchy import HierState
from optdrive.options.modes import get_mode
from optdrive.sim.env import Env
from optdrive.sim.idm_ego import idm_ego_action


class Policy(Protocol):
    mode: str

    def act(self, key, state: HierState, obs, params, env_params) -> Any: ...


@dataclass(frozen=True)
class RandomPolicy:
    """Uniformly random master: continuous parts in [-1, 1], a uniform open choice."""

    mode: str = "continuous"

    def act(self, key, state, obs, params, env_params):
        return get_mode(self.mode).random(key, state.mask)


@dataclass(frozen=True)
class ZeroPolicy:
    """Low-level action 0 (continuous mode): keep speed and offset, within the bounds."""

    mode: str = "continuous"

    def act(self, key, state, obs, params, env_params):
        return jnp.zeros(2, jnp.float32)


@dataclass(frozen=True, eq=False)
class IDMPolicy:
    """The IDM/MOBIL reference ego (continuous mode): the traffic's own logic at the speed
    limit, handed to the env as a normalised action so the safety bounds still apply."""

    env: Env
    mode: str = "continuous"

    def act(self, key, state, obs, params, env_params):
        return idm_ego_action(self.env, state.sim, env_params)


FIXED = ("idm", "random", "zero")
"""Names of the fixed (not learned) policies, for `fixed_policy`."""


def fixed_policy(name: str, env: Env, mode: str = "continuous") -> Policy:
    """The fixed policy `name` (one of FIXED) driving `mode` (idm and zero: continuous)."""
    get_mode(mode)
    if name == "random":
        return RandomPolicy(mode)
    if name not in FIXED:
        raise ValueError(f"policy={name!r}: must be one of {FIXED}")
    if mode != "continuous":
        raise ValueError(f"policy={name!r} drives the continuous mode, not mode={mode!r}")
    return IDMPolicy(env) if name == "idm" else ZeroPolicy()
