"""The policies shipped with the package (optdrive/pretrained): each loads, drives the
overtaking benchmark without a collision and overtakes there, and reaches the scores
recorded with it when it was exported. The mechanism itself (export, load, CLI) is tested
on a tiny sweep in tests/experiments/test_sweep.py."""

import jax
import numpy as np
import pytest

from optdrive.rollout import rollout
from optdrive.rollout.metrics import lane_change_stats
from optdrive.train import pretrained

SHIPPED = pretrained.available()

pytestmark = [
    pytest.mark.slow,  # compiles each shipped policy's evaluation
    pytest.mark.skipif(not SHIPPED, reason="no policy ships with the package yet"),
]


@pytest.mark.parametrize("name", SHIPPED or ["none"])
def test_a_shipped_policy_scores_as_recorded(name):
    run = pretrained.load_pretrained(name)
    meta = pretrained.meta(name)
    assert run.config.setup == name == meta["setup"] and run.seeds == [0]
    got = pretrained.record_scores(run)
    for part, want in meta["scores"].items():
        assert got[part]["collisions"] == want["collisions"] == 0, part
        assert got[part]["reward_mean"] == pytest.approx(want["reward_mean"], abs=1e-5), part


@pytest.mark.parametrize("name", SHIPPED or ["none"])
def test_a_shipped_policy_overtakes_without_collision(name):
    run = pretrained.load_pretrained(name)
    he = run.env("overtaking")
    tr = rollout(he, run.policy, jax.random.PRNGKey(3), 400, policy_params=run.seed_params())
    assert not np.asarray(tr.collision).any()
    # it leaves the slow car's lane: at least one completed lane change
    assert lane_change_stats(tr, he.env.road, he.env.config.dt)["count"] >= 1
