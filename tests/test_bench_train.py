"""The training bench's arithmetic count (XLA's cost analysis of the gradient steps)."""

import dataclasses

import pytest

from optdrive.agents.base import make_learner
from optdrive.agents.config import AgentConfig
from optdrive.bench_train import update_flops_per_row

OBS = 66


def test_hybrid_counts_one_more_critic_forward_than_continuous():
    """P-DQN's extra work over STD3 is the online critic on s' (Algorithm 3's argmax):
    2 flops per multiply-add of a 67-64-32-4 forward, plus its three wider outputs in the
    other critic passes (a few %)."""
    cfg = AgentConfig()
    cont = update_flops_per_row(make_learner("continuous", cfg, OBS), cfg)
    hyb = update_flops_per_row(make_learner("hybrid", cfg, OBS), cfg)
    forward = 2 * ((OBS + 1) * 64 + 64 * 32 + 32 * 4)
    assert 1.0 < (hyb - cont) / forward < 1.2
    # the count is of every gradient step, not a fraction of one: a critic step alone
    # (forward and backward of two twins) is more than 3 forwards
    assert cont > 6 * forward


def test_delayed_actor_updates_are_averaged_over_their_stride():
    cfg = AgentConfig()
    every = dataclasses.replace(cfg, actor_stride=1, target_stride=1)
    delayed = update_flops_per_row(make_learner("continuous", cfg, OBS), cfg)
    each = update_flops_per_row(make_learner("continuous", every, OBS), every)
    assert each > delayed * 1.1
    # options have no actor: only the target averaging is delayed
    opts = update_flops_per_row(make_learner("options", cfg, OBS), cfg)
    assert opts == pytest.approx(
        update_flops_per_row(make_learner("options", every, OBS), every), rel=0.05
    )
