"""The compiled training loop: determinism per key, seeds differ, counters, no retrace."""

import chex
import jax
import numpy as np
import pytest

from optdrive.train import make_train
from tests.train.conftest import tiny


def _train(tr, key, episodes=3):
    """Episodes only (no evaluation): the loop of Trainer.__call__ without its extras."""
    ts, hist = tr.init(key), []
    for _ in range(episodes):
        ts, m = tr.episode(ts)
        hist.append(jax.tree_util.tree_map(np.asarray, m))
    return ts, hist


def _params(ts):
    return jax.tree_util.tree_leaves((ts.seeds.learner.critic, ts.seeds.learner.actor))


@pytest.mark.parametrize("setup", ["continuous", "options", "combined", "hybrid"])
def test_same_key_same_parameters_and_seeds_differ(setup):
    tr = make_train(tiny(setup))
    key = jax.random.PRNGKey(3)
    a, hist = _train(tr, key)
    b, _ = _train(tr, key)
    for x, y in zip(_params(a), _params(b), strict=True):
        np.testing.assert_array_equal(np.asarray(x), np.asarray(y))
    # seed 0 and seed 1 of one run learn different parameters
    assert any(not np.allclose(np.asarray(x)[0], np.asarray(x)[1]) for x in _params(a))
    # counters: 3 episodes of 40 steps, gradient steps only after the 40-step warm-up
    assert int(a.episode) == 3 and int(a.env_steps) == 120 and int(a.grad_steps) == 80
    assert np.isnan(hist[0]["critic_loss"]).all() and np.isfinite(hist[-1]["critic_loss"]).all()
    assert all(int(np.sum(h["collisions"])) == 0 for h in hist)  # the safety layer holds


def test_another_base_seed_gives_other_parameters():
    tr = make_train(tiny("hybrid"))
    a, _ = _train(tr, jax.random.PRNGKey(0), 2)
    b, _ = _train(tr, jax.random.PRNGKey(1), 2)
    assert any(not np.allclose(x, y) for x, y in zip(_params(a), _params(b), strict=True))


def test_episode_compiles_once():
    tr = make_train(tiny("options", episode_steps=8, warmup_steps=16))
    ts = tr.init(jax.random.PRNGKey(0))
    counted = chex.assert_max_traces(tr._episode, n=1)
    episode = jax.jit(counted, donate_argnums=0)
    for _ in range(3):
        ts, _ = episode(ts)
    assert int(ts.episode) == 3


def test_replay_holds_what_the_targets_need():
    tr = make_train(tiny("combined"))
    ts, _ = _train(tr, jax.random.PRNGKey(0), 1)
    buf = ts.seeds.buffer
    assert np.asarray(buf.size).tolist() == [40, 40]
    rows = jax.tree_util.tree_map(lambda x: x[0, :40], buf.data)
    t = tr.codec.decode(rows)
    mask = np.asarray(t["next_mask"])
    assert mask.shape == (40, 16) and mask.any(axis=1).all()  # some choice is always open
    # consecutive transitions chain: s' of step t is s of step t + 1
    np.testing.assert_array_equal(np.asarray(t["next_obs"][:-1]), np.asarray(t["obs"][1:]))
    assert ((np.asarray(t["a_disc"]) >= 0) & (np.asarray(t["a_disc"]) < 16)).all()
