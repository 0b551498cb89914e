"""Rollouts: policies drive a HierarchicalEnv in one `lax.scan`; one metrics set over them."""

from optdrive.rollout.core import Trajectory, bound_violation, reset_keys, rollout, rollouts
from optdrive.rollout.policy import (
    FIXED,
    ChoicePolicy,
    IDMPolicy,
    Policy,
    RandomPolicy,
    SweepPolicy,
    ZeroPolicy,
    fixed_policy,
)

__all__ = [
    "ChoicePolicy",
    "FIXED",
    "IDMPolicy",
    "Policy",
    "RandomPolicy",
    "SweepPolicy",
    "Trajectory",
    "ZeroPolicy",
    "bound_violation",
    "fixed_policy",
    "reset_keys",
    "rollout",
    "rollouts",
]
