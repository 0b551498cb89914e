"""Evaluation episodes of a learned (or its random) master policy, vmapped over episodes.

An episode runs `steps` MDP steps from a reset, or until it ends (the steps after a
collision do not count): `optdrive.rollout` with the learner's GreedyPolicy or
LearnerRandomPolicy. The metrics are `optdrive.rollout.metrics.episode_metrics`, each (E,).
"""

from __future__ import annotations

from optdrive.agents.base import Learner, LearnerState
from optdrive.agents.policy import GreedyPolicy, LearnerRandomPolicy
from optdrive.options.hierarchy import HierarchicalEnv
from optdrive.rollout import rollouts
from optdrive.rollout.metrics import episode_metrics

POLICIES = ("greedy", "random")


def make_evaluator(he: HierarchicalEnv, learner: Learner, steps: int, episodes: int):
    """fn(learner_state, key, policy='greedy', params=None) -> metrics dict of (E,) arrays."""
    cfg = he.env.config
    by_name = {"greedy": GreedyPolicy(learner), "random": LearnerRandomPolicy(learner)}

    def evaluate(ls: LearnerState, key, policy: str = "greedy", params=None):
        if policy not in POLICIES:
            raise ValueError(f"policy={policy!r}: must be one of {POLICIES}")
        params = he.default_params if params is None else params
        tr = rollouts(he, by_name[policy], key, steps, episodes, params=params, policy_params=ls)
        return episode_metrics(tr, he.env.road, cfg.dt, cfg.d_max)

    return evaluate
