"""Rollouts: policies drive a HierarchicalEnv in one `lax.scan`; one metrics set over them."""

from optdrive.rollout.core import Trajectory, rollout, rollouts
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
    "fixed_policy",
    "rollout",
    "rollouts",
]
