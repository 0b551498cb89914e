"""Evaluation episodes of a learned (or its random) master policy, vmapped over episodes.

An episode runs `steps` MDP steps from a reset, or until it ends (the steps after a
collision do not count): `optdrive.rollout` with the learner's GreedyPolicy or
LearnerRandomPolicy. The metrics are `optdrive.rollout.metrics.episode_metrics`, each (E,).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from optdrive.agents.base import Learner, LearnerState
from optdrive.agents.greedy import GreedyPolicy, LearnerRandomPolicy
from optdrive.options.hierarchy import HierarchicalEnv
from optdrive.rollout import ChoicePolicy, rollouts
from optdrive.rollout.metrics import episode_metrics

POLICIES = ("greedy", "random")


def make_evaluator(he: HierarchicalEnv, learner: Learner, steps: int, episodes: int):
    """fn(learner_state, key, policy='greedy', params=None) -> metrics dict of (E,) arrays.

    policy: one of POLICIES, or a tuple of them: metrics (P, E) then, all P drivers in one
    program (ChoicePolicy vmapped over them: one compilation instead of P; the same
    episodes and draws as P separate calls)."""
    cfg = he.env.config
    by_name = {"greedy": GreedyPolicy(learner), "random": LearnerRandomPolicy(learner)}

    def evaluate(ls: LearnerState, key, policy: str | tuple = "greedy", params=None):
        names = policy if isinstance(policy, tuple) else (policy,)
        for name in names:
            if name not in POLICIES:
                raise ValueError(f"policy={name!r}: must be one of {POLICIES}")
        params = he.default_params if params is None else params

        def run(drive, pp):
            tr = rollouts(he, drive, key, steps, episodes, params=params, policy_params=pp)
            return episode_metrics(tr, he.env.road, cfg.dt, cfg.d_max)

        if not isinstance(policy, tuple):
            return run(by_name[policy], ls)
        choice = ChoicePolicy(tuple(by_name[n] for n in names))
        return jax.vmap(lambda i: run(choice, (i, ls)))(jnp.arange(len(names)))

    return evaluate
