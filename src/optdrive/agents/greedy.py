"""A learner's greedy master policy as a rollout `Policy` (see optdrive.rollout.policy)."""

from __future__ import annotations

from dataclasses import dataclass

from optdrive.agents.base import Learner
from optdrive.options.modes import Mode


@dataclass(frozen=True, eq=False)
class LearnerPolicy:
    """Base of the policies a learner drives: its mode is the learner's."""

    learner: Learner

    @property
    def mode(self) -> Mode:
        return self.learner.mode


class GreedyPolicy(LearnerPolicy):
    """act(key, state, obs, params = LearnerState, env_params): the learner's greedy choice
    among state.mask (eps = sigma = 0). The learner state is the policy's params, so one
    policy rolls out many seeds under a vmap."""

    def act(self, key, state, obs, params, env_params):
        return self.learner.master(*self.learner.greedy(params, obs, state.mask))


class LearnerRandomPolicy(LearnerPolicy):
    """The learner's uniformly random master (its warm-up behaviour), for the claim that a
    learned policy beats its random master."""

    def act(self, key, state, obs, params, env_params):
        return self.learner.master(*self.learner.random_action(key, state.mask))
