"""The functional env: jit equals no-jit, one trace, determinism, long rollouts, bad input."""

import chex
import jax
import jax.numpy as jnp
import numpy as np
import pytest

import optdrive
from optdrive.sim import EnvParams, SimConfig
from optdrive.sim.idm_ego import idm_ego_action

ENV = optdrive.make()
P = ENV.default_params


def _rollout(env, key, steps, policy="idm", params=P):
    obs, state = env.reset(key, params)

    def body(st, k):
        if policy == "idm":
            a = idm_ego_action(env, st, params)
        else:
            a = jax.random.uniform(k, (2,), minval=-1, maxval=1)
        obs, st, r, term, trunc, info = env.step(k, st, a, params)
        return st, (obs, r, term, trunc, info["other_collisions"], st.v[0])

    return jax.lax.scan(body, state, jax.random.split(key, steps))


@pytest.mark.slow  # compiles its own env programs (or runs op by op)
def test_jit_equals_no_jit():
    key = jax.random.PRNGKey(3)
    obs, state = ENV.reset(key, P)
    obs_j, state_j = jax.jit(ENV.reset)(key, P)
    np.testing.assert_allclose(obs, obs_j, rtol=1e-5, atol=1e-5)
    a = jnp.array([0.3, -0.2])
    out = ENV.step(key, state, a, P)
    out_j = jax.jit(ENV.step)(key, state_j, a, P)
    for x, y in zip(jax.tree_util.tree_leaves(out), jax.tree_util.tree_leaves(out_j), strict=True):
        np.testing.assert_allclose(
            np.asarray(x, np.float64), np.asarray(y, np.float64), rtol=1e-5, atol=1e-4
        )


def test_step_traces_once():
    env = optdrive.make()

    @jax.jit
    @chex.assert_max_traces(n=1)
    def step(key, state, action, params):
        return env.step(key, state, action, params)

    _, state = jax.jit(env.reset)(jax.random.PRNGKey(0), P)  # one program, not op by op
    for i in range(4):
        _, state, *_ = step(jax.random.PRNGKey(i), state, jnp.array([0.1 * i, 0.0]), P)
    # new parameter values are traced, not static: still one trace
    step(jax.random.PRNGKey(9), state, jnp.zeros(2), P.replace(speed_limit=25.0))


@pytest.mark.slow  # compiles its own env programs (or runs op by op)
def test_same_key_same_rollout_different_keys_differ():
    run = jax.jit(lambda k: _rollout(ENV, k, 200, policy="random"))
    a = run(jax.random.PRNGKey(1))
    b = run(jax.random.PRNGKey(1))
    c = run(jax.random.PRNGKey(2))
    for x, y in zip(jax.tree_util.tree_leaves(a), jax.tree_util.tree_leaves(b), strict=True):
        np.testing.assert_array_equal(np.asarray(x), np.asarray(y))
    assert not np.allclose(np.asarray(a[0].s), np.asarray(c[0].s))


@pytest.mark.slow  # compiles its own env programs (or runs op by op)
def test_long_idm_rollout_is_finite_and_collision_free():
    state, (obs, r, term, trunc, other, v) = jax.jit(lambda k: _rollout(ENV, k, 5000))(
        jax.random.PRNGKey(7)
    )
    assert np.all(np.isfinite(np.asarray(obs)))
    assert not np.any(np.asarray(term)), "the IDM/MOBIL ego collided"
    assert np.asarray(trunc)[-1] and np.asarray(trunc).sum() == 1  # truncated exactly at T
    assert int(np.asarray(other).sum()) == 0
    assert np.asarray(v).mean() > 15.0  # it drove, not stood still


def test_reward_in_range_and_components_in_info():
    _, state = ENV.reset(jax.random.PRNGKey(0), P)
    _, _, r, _, _, info = jax.jit(ENV.step)(jax.random.PRNGKey(0), state, jnp.zeros(2), P)
    assert 0.0 <= float(r) <= 1.0
    for k in ("p_f", "p_v", "p_c", "p_r"):
        assert 0.0 <= float(info[k]) <= 1.0


def test_non_finite_action_takes_emergency_action():
    _, state = ENV.reset(jax.random.PRNGKey(0), P)
    step = jax.jit(ENV.step_env)
    _, _, _, _, _, info = step(jax.random.PRNGKey(0), state, jnp.array([jnp.nan, 0.0]), P)
    assert bool(info["invalid_action"])
    assert float(info["dv"]) == pytest.approx(float(state.bounds[0]))  # full braking allowed
    _, _, _, _, _, ok = step(jax.random.PRNGKey(0), state, jnp.zeros(2), P)
    assert not bool(ok["invalid_action"])


def test_collision_terminates_with_minus_one():
    env = optdrive.make("cut_in")
    _, state = env.reset(jax.random.PRNGKey(0), env.default_params)
    # place vehicle 1 on top of the ego
    state = state.replace(s=state.s.at[1].set(state.s[0] + 1.0), d=state.d.at[1].set(state.d[0]))
    _, _, r, term, trunc, info = jax.jit(env.step_env)(
        jax.random.PRNGKey(0), state, jnp.zeros(2), env.default_params
    )
    assert bool(term) and not bool(trunc) and float(r) == -1.0


@pytest.mark.slow  # compiles its own env programs (or runs op by op)
def test_cut_in_is_survived():
    env = optdrive.make("cut_in")
    state, (obs, r, term, trunc, other, v) = jax.jit(
        lambda k: _rollout(env, k, 300, params=env.default_params)
    )(jax.random.PRNGKey(0))
    assert not np.any(np.asarray(term))
    assert np.asarray(v).min() < 27.0  # the ego had to slow down for the vehicle cutting in


@pytest.mark.parametrize(
    "field, kwargs",
    [
        ("n_lanes", {"n_lanes": 0}),
        ("dt", {"dt": 0.0}),
        ("dt", {"dt": -0.1}),
        ("n_vehicles", {"n_vehicles": 10_000}),
        ("road", {"road": "moon"}),
        ("scenario", {"scenario": "nowhere"}),
    ],
)
def test_impossible_config_names_field(field, kwargs):
    with pytest.raises(ValueError, match=field):
        SimConfig(**kwargs)


@pytest.mark.parametrize(
    "field, kwargs",
    [
        ("density_min", {"density_min": -1.0}),
        ("density_max", {"density_max": 200.0}),
        ("density_max", {"density_max": 40.0}),  # more than n_vehicles can hold
        ("speed_limit", {"speed_limit": float("nan")}),
    ],
)
def test_impossible_params_name_field(field, kwargs):
    with pytest.raises(ValueError, match=field):
        optdrive.Env(SimConfig(), EnvParams(**kwargs))


@pytest.mark.slow  # compiles its own env programs (or runs op by op)
def test_batched_reset_and_step_vmap():
    keys = jax.random.split(jax.random.PRNGKey(0), 8)
    # jitted: vmap is under test here, not eager execution (test_jit_equals_no_jit)
    obs, state = jax.jit(jax.vmap(ENV.reset, in_axes=(0, None)))(keys, P)
    assert obs.shape == (8, ENV.obs_size)
    obs2, state2, r, term, trunc, _ = jax.jit(jax.vmap(ENV.step, in_axes=(0, 0, 0, None)))(
        keys, state, jnp.zeros((8, 2)), P
    )
    assert r.shape == (8,) and np.all(np.isfinite(np.asarray(obs2)))
    # densities vary per environment through traced params
    dens = jnp.linspace(2.0, 10.0, 8)
    params = jax.vmap(lambda d: P.replace(density_min=d, density_max=d))(dens)
    _, st = jax.jit(jax.vmap(ENV.reset))(keys, params)
    counts = np.asarray(st.valid.sum(-1))
    assert np.all(np.diff(counts) >= 0) and counts[-1] > counts[0]


@pytest.mark.slow  # compiles its own env programs (or runs op by op)
def test_step_batch_equals_vmapped_step():
    """The cond-based batched auto-reset gives what vmapping `step` gives, resets included."""
    params = P.replace(max_steps=3)  # force resets within a few steps
    keys = jax.random.split(jax.random.PRNGKey(4), 5)
    _, state = ENV.reset_batch(keys, params)
    vstep = jax.jit(jax.vmap(ENV.step, in_axes=(0, 0, 0, None)))
    bstep = jax.jit(ENV.step_batch)
    sa = sb = state
    for t in range(5):
        ks = jax.random.split(jax.random.PRNGKey(10 + t), 5)
        a = jax.random.uniform(jax.random.PRNGKey(20 + t), (5, 2), minval=-1, maxval=1)
        oa, sa, ra, ta, ua, _ = vstep(ks, sa, a, params)
        ob, sb, rb, tb, ub, _ = bstep(ks, sb, a, params)
        np.testing.assert_allclose(np.asarray(oa), np.asarray(ob), atol=1e-5)
        np.testing.assert_allclose(np.asarray(ra), np.asarray(rb), atol=1e-6)
        np.testing.assert_array_equal(np.asarray(ua), np.asarray(ub))
    assert int(np.asarray(sa.t).max()) <= 3
