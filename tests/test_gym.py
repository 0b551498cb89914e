"""The Gymnasium adapter: API conformance, seeding, input checks, rendering."""

import warnings

import gymnasium
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import optdrive  # noqa: F401  (registers optdrive/Highway-v0)
from optdrive.gym import HighwayEnv
from optdrive.sim import EnvParams, SimConfig

ENV_ID = "optdrive/Highway-v0"


@pytest.fixture(scope="module")
def env():
    e = gymnasium.make(ENV_ID, render_mode="rgb_array")
    yield e
    e.close()


def _quiet_check(e):
    with warnings.catch_warnings():
        # the observation space is unbounded on purpose; the wrapper warning is expected
        warnings.filterwarnings("ignore", message=".*infinity.*")
        warnings.filterwarnings("ignore", message=".*different from the unwrapped.*")
        check_env(e)


def test_make_and_check_env(env):
    assert isinstance(env.unwrapped, HighwayEnv)
    assert env.observation_space.shape == (env.unwrapped.sim.obs_size,)
    assert env.action_space.shape == (2,)
    _quiet_check(env.unwrapped)
    _quiet_check(env)


def test_step_returns_numpy_and_python_types(env):
    obs, info = env.reset(seed=0)
    assert obs.dtype == np.float32 and obs.shape == env.observation_space.shape
    assert np.all(np.isfinite(obs))
    obs, r, term, trunc, info = env.step(np.zeros(2, np.float32))
    assert isinstance(r, float) and isinstance(term, bool) and isinstance(trunc, bool)
    assert obs.dtype == np.float32 and np.all(np.isfinite(obs))
    for k, v in info.items():
        assert isinstance(v, bool | int | float | np.ndarray), (k, type(v))
    assert info["bounds"].shape == (4,)
    assert -1.0 <= r <= 1.0


def test_same_seed_same_episode_different_seeds_differ(env):
    def episode(seed):
        obs, _ = env.reset(seed=seed)
        out = [obs]
        for a in ([0.5, -0.2], [-1.0, 1.0], [0.0, 0.0]):
            out.append(env.step(np.array(a, np.float32))[0])
        return np.stack(out)

    a, b, c = episode(7), episode(7), episode(8)
    np.testing.assert_array_equal(a, b)
    assert not np.allclose(a[0], c[0])
    # without a seed the stream continues: the next episode differs from the seeded one
    env.reset(seed=7)
    first = env.reset()[0]
    assert not np.allclose(first, a[0])


@pytest.mark.parametrize(
    "action, match",
    [
        (np.array([np.nan, 0.0], np.float32), "finite"),
        (np.array([0.0, np.inf], np.float32), "finite"),
        (np.array([1.5, 0.0], np.float32), r"\[1\.5, 0\.0\]: outside the action space"),
        (np.array([0.0, -1.001], np.float32), "outside the action space"),
        (np.zeros(3, np.float32), r"shape \(3,\)"),
        (np.zeros((1, 2), np.float32), r"shape \(1, 2\)"),
        ("left", "action"),
    ],
)
def test_bad_action_raises(env, action, match):
    env.reset(seed=0)
    with pytest.raises(ValueError, match=match):
        env.unwrapped.step(action)


def test_state_property_is_the_simulator_state(env):
    from optdrive.sim import SimState

    obs, _ = env.reset(seed=2)
    state = env.unwrapped.state
    assert isinstance(state, SimState) and int(state.t) == 0
    env.step(np.zeros(2, np.float32))
    assert int(env.unwrapped.state.t) == 1


def test_render_rgb_array(env):
    env.reset(seed=1)
    env.step(env.action_space.sample())
    frame = env.render()
    w, h = env.unwrapped.render_size
    assert frame.dtype == np.uint8 and frame.shape == (h, w, 3)
    assert frame.std() > 5.0 and len(np.unique(frame.reshape(-1, 3), axis=0)) > 10


def test_truncation_at_max_steps():
    e = HighwayEnv(params=EnvParams(max_steps=3))
    e.reset(seed=0)
    flags = [e.step(np.zeros(2))[3] for _ in range(3)]
    assert flags == [False, False, True]


def test_steps_equal_the_pure_pieces_with_the_same_keys():
    """The env's packed state and params (`Flat`) change nothing: five steps equal the
    functional reset/outputs pieces run on the unpacked pytrees with the same keys (to
    float rounding: two programs XLA compiled and fused differently)."""
    import jax
    import jax.numpy as jnp

    from optdrive.gym import pieces

    e = HighwayEnv(params=EnvParams(max_steps=50))
    obs, _ = e.reset(seed=4)
    pc = pieces(e.sim, "continuous")
    state = e.state
    state = jax.tree_util.tree_map(jnp.copy, state)  # the env donates its own
    outputs = jax.jit(pc.outputs)
    rng = np.random.default_rng(0)
    for _ in range(5):
        a = rng.uniform(-1, 1, 2).astype(np.float32)
        obs, r, term, trunc, info = e.step(a)
        pair = (jnp.asarray(a), jnp.zeros((), jnp.int32))  # the continuous mode's stored pair
        state, out = outputs(e._key, state, pair, e.params)
        np.testing.assert_allclose(obs, np.asarray(out["obs"]), rtol=1e-5, atol=1e-6)
        assert r == pytest.approx(float(out["reward"]), abs=1e-6)
        assert term == bool(out["terminated"])
        assert info["t"] == int(state.t) == int(e.state.t)
    mine_and_ref = zip(
        jax.tree_util.tree_leaves(e.state), jax.tree_util.tree_leaves(state), strict=True
    )
    for mine, ref in mine_and_ref:
        np.testing.assert_allclose(np.asarray(mine), np.asarray(ref), rtol=1e-5, atol=1e-5)


def test_flat_round_trips_a_pytree_of_mixed_dtypes():
    from optdrive.gym import flat_of, flatten, unflatten

    tree = {
        "a": np.arange(6, dtype=np.float32).reshape(2, 3),
        "b": np.array([True, False]),
        "c": np.int32(7),
        "d": np.array([1.5], np.float32),
    }
    flat = flat_of(tree)
    bufs = flatten(flat, tree)
    assert [b.dtype for b in bufs] == list(flat.dtypes) and len(bufs) == 3
    back = unflatten(flat, bufs)
    for k in tree:
        assert back[k].dtype == tree[k].dtype
        np.testing.assert_array_equal(np.asarray(back[k]), tree[k])


def test_params_that_the_compiled_dtype_cannot_hold_raise_naming_the_field():
    e = HighwayEnv(params=EnvParams(max_steps=3))
    e.reset(seed=0)
    with pytest.raises(ValueError, match=r"max_steps=2.5"):
        e.reset(options={"params": EnvParams(max_steps=2.5)})
    e.reset(options={"params": EnvParams(max_steps=2)})  # integers for floats are fine
    assert [e.step(np.zeros(2))[3] for _ in range(2)] == [False, True]


def test_constructor_errors():
    with pytest.raises(ValueError, match="not both"):
        HighwayEnv(config=SimConfig(), n_vehicles=10)
    with pytest.raises(ValueError, match="scenario"):
        HighwayEnv(config=SimConfig(scenario="overtaking"), scenario="cut_in")
    with pytest.raises(ValueError, match="render_mode"):
        HighwayEnv(render_mode="human")
    with pytest.raises(ValueError, match="n_vehicles"):
        HighwayEnv(n_vehicles=0)
    with pytest.raises(RuntimeError, match="reset"):
        HighwayEnv().step(np.zeros(2))
