"""The one rollout loop: one episode or autoreset, determinism, jit = no-jit, policies."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from optdrive.options.hierarchy import HierarchicalEnv
from optdrive.rollout import IDMPolicy, RandomPolicy, Trajectory, metrics, rollout, rollouts
from optdrive.sim import EnvParams, SimConfig
from optdrive.sim.env import Env

ENV = Env(SimConfig(n_vehicles=12, road="circuit"), EnvParams(density_min=2, density_max=2))


def _run(mode, steps, key, **kw):
    he = HierarchicalEnv(ENV, mode)
    return jax.jit(lambda k: rollout(he, RandomPolicy(mode), k, steps, **kw))(key)


@pytest.mark.slow  # compiles rollouts of its own shapes (or runs op by op)
@pytest.mark.parametrize("mode", ["continuous", "hybrid"])
def test_jit_equals_no_jit_and_each_key_gives_its_own_episode(mode):
    he = HierarchicalEnv(ENV, mode)
    key = jax.random.PRNGKey(3)
    eager = rollout(he, RandomPolicy(mode), key, 8)
    jitted = _run(mode, 8, key)
    for a, b in zip(
        jax.tree_util.tree_leaves(eager), jax.tree_util.tree_leaves(jitted), strict=True
    ):
        np.testing.assert_allclose(np.asarray(a), np.asarray(b), rtol=1e-5, atol=1e-5)
    again = _run(mode, 8, key)
    np.testing.assert_array_equal(np.asarray(again.d), np.asarray(jitted.d))
    other = _run(mode, 8, jax.random.PRNGKey(4))
    assert not np.array_equal(np.asarray(other.v), np.asarray(jitted.v))


@pytest.mark.slow  # compiles rollouts of its own shapes (or runs op by op)
def test_the_loop_is_the_env_step_by_step():
    """Reference: the same keys through HierarchicalEnv.step_env by hand."""
    he, policy = HierarchicalEnv(ENV, "options"), RandomPolicy("options")
    key = jax.random.PRNGKey(7)
    tr = rollout(he, policy, key, 5)
    k_reset, k_run = jax.random.split(key)
    obs, hs = he.reset(k_reset, ENV.default_params)
    for t, k in enumerate(jax.random.split(k_run, 5)):
        k_act, k_step, _ = jax.random.split(k, 3)
        a = policy.act(k_act, hs, obs, None, ENV.default_params)
        obs, hs, r, *_ = he.step_env(k_step, hs, a, ENV.default_params)
        assert float(tr.reward[t]) == pytest.approx(float(r), rel=1e-6)
        assert float(tr.d[t]) == pytest.approx(float(hs.sim.d[0]), abs=1e-6)


def test_one_episode_ends_at_truncation_and_the_state_is_frozen():
    params = ENV.default_params.replace(max_steps=20)
    he = HierarchicalEnv(ENV, "continuous")
    tr = jax.jit(lambda k: rollout(he, IDMPolicy(ENV), k, 30, params=params, keep_states=True))(
        jax.random.PRNGKey(0)
    )
    alive = np.asarray(tr.alive)
    assert alive[:20].all() and not alive[20:].any()
    assert np.asarray(tr.truncated).nonzero()[0].tolist() == [19]
    assert (np.asarray(tr.reward)[20:] == 0).all()
    np.testing.assert_array_equal(np.asarray(tr.states.s)[20:], np.asarray(tr.states.s)[19:-1])
    assert np.asarray(tr.first).nonzero()[0].tolist() == [0]


@pytest.mark.slow  # compiles rollouts of its own shapes (or runs op by op)
def test_autoreset_counts_every_step_and_marks_where_episodes_begin():
    params = ENV.default_params.replace(max_steps=10)
    tr = _run("combined", 25, jax.random.PRNGKey(1), params=params, autoreset=True)
    assert np.asarray(tr.alive).all()
    assert np.asarray(tr.truncated).nonzero()[0].tolist() == [9, 19]
    assert np.asarray(tr.first).nonzero()[0].tolist() == [0, 10, 20]


@pytest.mark.slow  # compiles rollouts of its own shapes (or runs op by op)
def test_batched_rollouts_probe_and_a_policy_of_another_mode():
    he = HierarchicalEnv(ENV, "hybrid")
    tr = jax.jit(
        lambda k: rollouts(
            he, RandomPolicy("hybrid"), k, 6, 3, probe=lambda hs, p: jnp.sum(hs.mask)
        )
    )(jax.random.PRNGKey(2))
    assert isinstance(tr, Trajectory) and tr.d.shape == (3, 6) and tr.probe.shape == (3, 6)
    assert (np.asarray(tr.probe) >= 1).all()  # an open lateral choice in every state
    with pytest.raises(ValueError, match="mode"):
        rollout(he, RandomPolicy("options"), jax.random.PRNGKey(0), 3)


@pytest.mark.slow  # compiles rollouts of its own shapes (or runs op by op)
@pytest.mark.parametrize("rule", [0.0, 1.0])
def test_reward_costs_recompose_the_reward_of_a_rollout(rule):
    """1 - the sum of the costs, recomputed from the traces (v, d, gap, right_open), is
    each episode's reward_mean under either keep-right rule: the traces hold what the
    reward saw."""
    he = HierarchicalEnv(ENV, "combined")
    params = ENV.default_params.replace(keep_right_rule=rule)
    tr = jax.jit(lambda k: rollouts(he, RandomPolicy("combined"), k, 60, 3, params=params))(
        jax.random.PRNGKey(4)
    )
    m = metrics.episode_metrics(tr, ENV.road, ENV.config.dt, ENV.config.d_max)
    costs = metrics.reward_costs(tr, ENV.road, params)
    assert set(costs) == set(metrics.COSTS)
    total = sum(np.asarray(c, np.float64) for c in costs.values())
    np.testing.assert_allclose(1.0 - total, np.asarray(m["reward_mean"]), atol=1e-6)
    assert (np.asarray(costs["cost_speed"]) > 0).all()  # random masters miss the limit
