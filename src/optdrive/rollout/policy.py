"""Policies: what drives the ego through a `HierarchicalEnv` in a rollout.

A policy is any object with a `mode` (the `Mode` it drives, from `options.modes.MODES`)
and a pure method

    act(key, state: HierState, obs (O,), params, env_params) -> master action of that mode

`params` are the policy's own parameters (a learner's network weights: a pytree that can
be vmapped over seeds; None for the fixed drivers), `env_params` the episode's EnvParams
(the IDM/MOBIL ego drives by its speed limit and traffic model). The open choices are in
`state.mask`. Learned policies live with their learners (`agents.greedy.GreedyPolicy`).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Protocol

import jax
import jax.numpy as jnp

from optdrive.options.hierarchy import HierState
from optdrive.options.modes import CONTINUOUS, Mode, get_mode
from optdrive.sim.env import Env
from optdrive.sim.idm_ego import idm_ego_action


class Policy(Protocol):
    mode: Mode

    def act(self, key, state: HierState, obs, params, env_params) -> Any: ...


@dataclass(frozen=True)
class RandomPolicy:
    """Uniformly random master: continuous parts in [-1, 1], a uniform open choice."""

    mode: Mode = CONTINUOUS

    def __post_init__(self):
        object.__setattr__(self, "mode", get_mode(self.mode))  # a name is looked up

    def act(self, key, state, obs, params, env_params):
        return self.mode.random(key, state.mask)


@dataclass(frozen=True)
class ZeroPolicy:
    """Low-level action 0 (continuous mode): keep speed and offset, within the bounds."""

    mode: Mode = field(default=CONTINUOUS, init=False)

    def act(self, key, state, obs, params, env_params):
        return jnp.zeros(2, jnp.float32)


@dataclass(frozen=True)
class SweepPolicy:
    """Full lateral authority, edge to edge (continuous mode): a worst case for safety.

    It steers as hard as the bounds allow in the direction it is heading (left from
    straight) and turns round only where that bound has closed (less than 5 cm left), so
    it sweeps across the road pushing into every lateral bound at the heading it has
    built up, as the one learned ego that left the road did. Speed: uniformly random.
    """

    mode: Mode = field(default=CONTINUOUS, init=False)

    def act(self, key, state, obs, params, env_params):
        sim = state.sim
        _, _, dd_lo, dd_hi = sim.bounds
        right = sim.gamma[0] < 0.0
        closed = jnp.where(right, dd_lo > -0.05, dd_hi < 0.05)
        go_right = right != closed
        x_v = jax.random.uniform(key, (), minval=-1.0, maxval=1.0)
        return jnp.stack([x_v, jnp.where(go_right, -1.0, 1.0)])


@dataclass(frozen=True)
class ChoicePolicy:
    """One of `policies` (all of one mode), picked per episode by a traced index: its
    params are (index (), the policies' shared params). Vmapped over the index, several
    drivers run in one compiled program, which compiles about as fast as one driver's
    (the env and the options dominate the program)."""

    policies: tuple

    def __post_init__(self):
        modes = {p.mode for p in self.policies}
        if len(modes) != 1:
            raise ValueError(f"policies: must all drive one mode, got {sorted(modes)}")

    @property
    def mode(self) -> Mode:
        return self.policies[0].mode

    def act(self, key, state, obs, params, env_params):
        index, shared = params
        branches = [lambda p=p: p.act(key, state, obs, shared, env_params) for p in self.policies]
        return jax.lax.switch(index, branches)


@dataclass(frozen=True, eq=False)
class IDMPolicy:
    """The IDM/MOBIL reference ego (continuous mode): the traffic's own logic at the speed
    limit, handed to the env as a normalised action so the safety bounds still apply."""

    env: Env
    mode: Mode = field(default=CONTINUOUS, init=False)

    def act(self, key, state, obs, params, env_params):
        return idm_ego_action(self.env, state.sim, env_params)


FIXED = ("idm", "random", "sweep", "zero")
"""Names of the fixed (not learned) policies, for `fixed_policy`."""


def fixed_policy(name: str, env: Env, mode: Mode | str = CONTINUOUS) -> Policy:
    """The fixed policy `name` (one of FIXED) driving `mode` (idm, sweep and zero drive the
    low-level action: a `direct` mode, continuous)."""
    mode = get_mode(mode)
    if name == "random":
        return RandomPolicy(mode)
    if name not in FIXED:
        raise ValueError(f"policy={name!r}: must be one of {FIXED}")
    if mode != CONTINUOUS:
        raise ValueError(f"policy={name!r} drives the continuous mode, not mode={mode.name!r}")
    return {"idm": IDMPolicy(env), "sweep": SweepPolicy(), "zero": ZeroPolicy()}[name]
