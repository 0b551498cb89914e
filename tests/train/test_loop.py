"""The compiled training loop: determinism per key, seeds differ, counters, no retrace."""

import dataclasses

import chex
import jax
import numpy as np
import pytest

from optdrive.train import make_train
from tests.train.conftest import tiny

pytestmark = pytest.mark.slow  # every test here trains: a training program per setup


def _train(tr, key, episodes=3):
    """Episodes only (no evaluation): the loop of Trainer.__call__ without its extras."""
    ts, hist = tr.init(key), []
    for _ in range(episodes):
        ts, m = tr.episode(ts)
        hist.append(jax.tree_util.tree_map(np.asarray, m))
    return ts, hist


def _params(ts):
    return jax.tree_util.tree_leaves((ts.seeds.learner.critic, ts.seeds.learner.actor))


# trains each setup twice (35-55 s a setup on 2 busy cores)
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
    # lane changes: the warm-up (episode 1) explores only; continuous has no options
    started = [h["lc_started_explore"] + h["lc_started_greedy"] for h in hist]
    assert int(hist[0]["lc_started_greedy"].sum()) == 0
    if setup == "continuous":
        assert all(int(s.sum()) == 0 for s in started)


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


@pytest.mark.parametrize("setup", ["continuous", "hybrid", "options"])
@pytest.mark.parametrize(("g0", "n"), [(3, 6), (4, 5), (1, 1), (0, 0)])
def test_stride_unrolled_updates_equal_one_step_at_a_time(setup, g0, n):
    """`_updates` (prologue, unrolled stride periods, epilogue) takes the same gradient steps
    as `update_from_noise` called once per step with a traced step index (real branches)."""
    tr = make_train(tiny(setup))
    ts, _ = _train(tr, jax.random.PRNGKey(5), 1)  # a filled buffer
    ls, bufs = ts.seeds.learner, ts.seeds.buffer
    key = jax.random.split(jax.random.PRNGKey(6), tr.config.seeds)
    got, sums, counts = jax.jit(tr._updates)(ls, bufs, key, jax.numpy.int32(g0), n)

    # the reference: the same draws, one jitted step at a time, step index traced
    from optdrive.agents import replay

    L = tr.learner
    idx, noise = tr.update_draws(bufs, key)

    @jax.jit
    def one(ls, i, step):
        def seed(ls, buf, ix, nz):
            return L.update_from_noise(ls, tr.codec.decode(replay.take(buf, ix)), nz, step)

        at = jax.tree_util.tree_map(lambda x: x[:, i], (idx, noise))
        return jax.vmap(seed)(ls, bufs, *at)

    ref, losses = ls, []
    for i in range(n):
        ref, m = one(ref, i, jax.numpy.int32(g0 + i))
        losses.append(np.asarray(m["critic_loss"]))
    for x, y in zip(jax.tree_util.tree_leaves(got), jax.tree_util.tree_leaves(ref), strict=True):
        np.testing.assert_allclose(np.asarray(x), np.asarray(y), rtol=1e-5, atol=1e-6)
    assert np.all(np.asarray(counts["critic_loss"]) == n)
    if n:
        np.testing.assert_allclose(np.asarray(sums["critic_loss"]), np.sum(losses, 0), rtol=1e-4)
        actor_steps = sum((g0 + i) % tr.config.agent.actor_stride == 0 for i in range(n))
        expect = actor_steps if setup != "options" else 0
        assert np.all(np.asarray(counts["actor_loss"]) == expect)


def test_flex_stores_its_deliberation_cost_in_the_replay_only():
    """A switch costs the learner's stored reward, never the episode's metrics: with a cost
    of 10, stored rewards below the environment's range (-1) appear, each 10 below one in
    it, while the metrics' rewards stay in [-1, 1]."""
    from optdrive.agents.pdqn import PDQN
    from optdrive.agents.registry import LEARNERS, register_learner
    from optdrive.options.modes import FLEX, MODES, register_mode

    costly = register_mode(dataclasses.replace(FLEX, name="flex_cost10", deliberation_cost=10.0))
    try:
        register_learner(costly, PDQN)
        tr = make_train(tiny("flex_cost10", episode_steps=200, warmup_steps=200))
        ts, hist = _train(tr, jax.random.PRNGKey(0), 1)
    finally:  # the registries other tests see stay the built-in ones
        MODES.pop("flex_cost10")
        LEARNERS.pop("flex_cost10", None)
    t = tr.codec.decode(jax.tree_util.tree_map(lambda x: x[0, :200], ts.seeds.buffer.data))
    r = np.asarray(t["reward"])
    switched = r < -1.0
    assert switched.any() and not switched.all()  # the random master interrupts sometimes
    assert np.all((r[switched] + 10.0 >= -1.0) & (r[switched] + 10.0 <= 1.0))
    assert np.all((r[~switched] >= -1.0) & (r[~switched] <= 1.0))
    assert np.all(hist[0]["reward_mean"] >= -1.0)
