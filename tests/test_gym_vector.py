"""The batched Gymnasium env: equal to B single envs step by step (SyncVectorEnv in
SAME_STEP mode is the reference), autoreset, seeding, input checks, make_vec, render."""

import json
import os
import subprocess
import sys
import textwrap

import gymnasium
import numpy as np
import pytest
from gymnasium.vector import AutoresetMode, SyncVectorEnv

import optdrive  # noqa: F401  (registers optdrive/Highway-v0 and its vector entry point)
from optdrive.gym import HighwayEnv
from optdrive.gym_vector import HighwayVectorEnv
from optdrive.sim import EnvParams

pytestmark = pytest.mark.slow  # each test compiles a vector env program of its own mode and shape

ENV_ID = "optdrive/Highway-v0"
# dense traffic and no safety layer: full-throttle egos collide at different steps, so
# episodes end at different times in different envs (staggered autoresets)
CRASHY = dict(
    params=EnvParams(safety_layer=0.0, max_steps=12, density_min=10.0, density_max=11.0),
    n_vehicles=60,
)
MASK_SIZE = {"continuous": 1, "options": 6, "combined": 16, "hybrid": 4}
TOL = dict(rtol=1e-5, atol=1e-5)  # vmapped and unbatched programs round differently


def _actions(mode, rng, masks):
    """A batch of valid actions: full throttle with random steering where continuous,
    random open choices elsewhere."""
    b = masks.shape[0]
    if mode == "continuous":
        return np.stack([np.ones(b), rng.uniform(-1, 1, b)], 1).astype(np.float32)
    picks = np.array([rng.choice(np.flatnonzero(m)) for m in masks])
    if mode == "hybrid":
        return (np.ones((b, 1), np.float32), picks)
    return picks


def _assert_infos_equal(got, want, where):
    assert set(got) == set(want), (where, sorted(set(got) ^ set(want)))
    for k, w in want.items():
        g = got[k]
        if k == "final_obs":
            for i, (gi, wi) in enumerate(zip(g, w, strict=True)):
                assert (gi is None) == (wi is None), (where, k, i)
                if wi is not None:
                    np.testing.assert_allclose(gi, wi, **TOL, err_msg=f"{where} {k}[{i}]")
        elif k == "final_info":
            _assert_infos_equal(g, w, f"{where} final_info")
        elif k.startswith("_"):
            np.testing.assert_array_equal(g, w, err_msg=f"{where} {k}")
        else:
            assert g.shape == w.shape, (where, k, g.shape, w.shape)
            np.testing.assert_allclose(
                np.asarray(g, np.float64), np.asarray(w, np.float64), **TOL, err_msg=f"{where} {k}"
            )


@pytest.mark.parametrize("mode", sorted(MASK_SIZE))
def test_each_env_equals_the_single_env_step_by_step(mode):
    b, steps = 5, 26
    venv = HighwayVectorEnv(b, mode=mode, **CRASHY)
    ref = SyncVectorEnv(
        [lambda: HighwayEnv(mode=mode, **CRASHY)] * b, autoreset_mode=AutoresetMode.SAME_STEP
    )
    assert venv.single_observation_space == ref.single_observation_space
    assert venv.single_action_space == ref.single_action_space
    assert venv.observation_space == ref.observation_space
    assert venv.action_space == ref.action_space

    obs, info = venv.reset(seed=11)
    obs_r, info_r = ref.reset(seed=11)
    np.testing.assert_allclose(obs, obs_r, **TOL)
    _assert_infos_equal(info, info_r, "reset")
    rng = np.random.default_rng(0)
    partial = ended = 0
    for t in range(steps):
        masks = venv.action_masks()
        want_masks = np.stack([e.action_masks() for e in ref.envs])
        np.testing.assert_array_equal(masks, want_masks, err_msg=f"masks at {t}")
        assert masks.shape == (b, MASK_SIZE[mode]) and masks.dtype == bool
        a = _actions(mode, rng, masks)
        obs, r, term, trunc, info = venv.step(a)
        obs_r, r_r, term_r, trunc_r, info_r = ref.step(a)
        assert obs.dtype == np.float32 and obs.shape == (b, venv.sim.obs_size)
        assert term.dtype == bool and trunc.dtype == bool and r.shape == (b,)
        np.testing.assert_allclose(obs, obs_r, **TOL, err_msg=f"obs at {t}")
        np.testing.assert_allclose(r, r_r, **TOL, err_msg=f"reward at {t}")
        np.testing.assert_array_equal(term, term_r, err_msg=f"terminated at {t}")
        np.testing.assert_array_equal(trunc, trunc_r, err_msg=f"truncated at {t}")
        _assert_infos_equal(info, info_r, f"step {t}")
        partial += 0 < (term | trunc).sum() < b
        ended += (term | trunc).any()
    assert ended >= 2  # all envs truncate at steps 12 and 24; continuous: collisions too
    if mode == "continuous":
        assert partial > 0, "no step where only some episodes ended"
    venv.close()


def test_make_vec_uses_the_vector_entry_point():
    venv = gymnasium.make_vec(
        ENV_ID, num_envs=3, vectorization_mode="vector_entry_point", mode="hybrid"
    )
    assert isinstance(venv.unwrapped, HighwayVectorEnv)
    assert venv.num_envs == 3
    assert venv.metadata["autoreset_mode"] == AutoresetMode.SAME_STEP
    assert venv.single_action_space == HighwayEnv(mode="hybrid").action_space
    assert venv.action_space[0].shape == (3, 1)
    obs, info = venv.reset(seed=0)
    assert obs.shape == (3, venv.unwrapped.sim.obs_size) and info["_t"].all()
    assert venv.unwrapped.action_masks().shape == (3, 4)
    obs, r, term, trunc, info = venv.step(venv.action_space.sample())
    assert np.all(np.isfinite(obs)) and (info["t"] == 1).all()
    # with no vectorization_mode given, the vector entry point is the default
    assert isinstance(gymnasium.make_vec(ENV_ID, num_envs=2).unwrapped, HighwayVectorEnv)
    venv.close()


def test_autoreset_same_step():
    venv = HighwayVectorEnv(2, params=EnvParams(max_steps=3))
    venv.reset(seed=4)
    a = np.zeros((2, 2), np.float32)
    for _ in range(2):
        obs_before = venv.step(a)[0]
    obs, _, term, trunc, info = venv.step(a)
    assert trunc.all() and not term.any()
    assert info["_final_obs"].all() and info["_final_info"].all()
    assert (info["final_info"]["t"] == 3).all() and (info["t"] == 0).all()
    # the returned obs starts the next episode; final_obs is where the last one ended
    for i in range(2):
        assert not np.allclose(obs[i], info["final_obs"][i])
        assert np.abs(info["final_obs"][i] - obs_before[i]).max() < 0.5  # one step on
    # every env ended: the step-only entries have no env left (as SyncVectorEnv)
    assert "p_f" not in info and "p_f" in info["final_info"]
    obs, _, _, trunc, info = venv.step(a)
    assert not trunc.any() and (info["t"] == 1).all() and "final_obs" not in info


def test_seeding_is_deterministic_and_per_env():
    venv = HighwayVectorEnv(3)
    a = np.full((3, 2), 0.3, np.float32)

    def rollout(seed):
        out = [venv.reset(seed=seed)[0]]
        out += [venv.step(a)[0] for _ in range(3)]
        return np.stack(out)

    x, y = rollout(5), rollout(5)
    np.testing.assert_array_equal(x, y)
    np.testing.assert_array_equal(rollout([5, 6, 7]), x)  # int s -> env i gets s + i
    z = rollout([7, None, 5])
    np.testing.assert_array_equal(z[:, 0], x[:, 2])
    np.testing.assert_array_equal(z[:, 2], x[:, 0])
    assert not np.allclose(x[0, 0], x[0, 1])  # different envs, different episodes
    # unseeded: every env goes on with its own stream, like HighwayEnv.reset()
    single = HighwayEnv()
    single.reset(seed=6)
    venv.reset(seed=5)
    np.testing.assert_allclose(venv.reset()[0][1], single.reset()[0], **TOL)
    assert not np.allclose(venv.reset()[0][0], x[0, 0])


BAD = {
    "continuous": [
        (np.array([np.nan, 0.0]), "finite"),
        (np.array([0.0, np.inf]), "finite"),
        (np.array([1.5, 0.0]), r"outside the action space \[-1, 1\]"),
        (np.array([0.0, -1.01]), "outside"),
    ],
    "combined": [(16, r"\[0, 16\)"), (-1, r"\[0, 16\)")],
    "hybrid": [
        ((np.array([np.nan]), 1), "finite"),
        ((np.array([2.0]), 1), "outside"),
        ((np.array([0.1]), 4), r"\[0, 4\)"),
    ],
}


@pytest.mark.parametrize(
    "mode, action, match", [(m, a, x) for m, cases in BAD.items() for a, x in cases]
)
def test_single_and_vector_envs_reject_the_same_actions(mode, action, match):
    single = HighwayEnv(mode=mode)
    single.reset(seed=0)
    with pytest.raises(ValueError, match=match):
        single.step(action)
    venv = HighwayVectorEnv(3, mode=mode)
    venv.reset(seed=0)
    good = venv.action_space.sample()
    if mode == "hybrid":
        batch = (good[0].copy(), good[1].copy())
        batch[0][1], batch[1][1] = action[0], action[1]
    else:
        batch = np.array(good).copy()
        batch[1] = action
    with pytest.raises(ValueError, match=match) as err:
        venv.step(batch)
    assert "env 1" in str(err.value)  # the offending env is named


def test_vector_input_errors():
    with pytest.raises(ValueError, match="num_envs"):
        HighwayVectorEnv(0)
    with pytest.raises(ValueError, match="mode"):
        HighwayVectorEnv(2, mode="teleport")
    with pytest.raises(ValueError, match="render_mode"):
        HighwayVectorEnv(2, render_mode="human")
    venv = HighwayVectorEnv(2)
    with pytest.raises(RuntimeError, match="reset"):
        venv.step(np.zeros((2, 2), np.float32))
    with pytest.raises(ValueError, match="2 seeds|seeds for num_envs"):
        venv.reset(seed=[1, 2, 3])
    with pytest.raises(ValueError, match="seed"):
        venv.reset(seed=-1)
    with pytest.raises(ValueError, match="seed"):
        venv.reset(seed=[1, "x"])
    venv.reset(seed=0)
    with pytest.raises(ValueError, match=r"shape \(2, 2\)"):
        venv.step(np.zeros(2, np.float32))  # one env's action for a batch of two
    ov = HighwayVectorEnv(2, mode="options")
    ov.reset(seed=0)
    with pytest.raises(ValueError, match="integers of shape"):
        ov.step(np.array([0.5, 1.0]))  # floats are no choices


def test_render_chosen_env():
    venv = HighwayVectorEnv(2, render_mode="rgb_array")
    venv.reset(seed=1)
    venv.step(np.zeros((2, 2), np.float32))
    frames = []
    for i in (0, 1):
        venv.render_env = i
        frames.append(venv.render())
    w, h = venv.render_size
    assert all(f.dtype == np.uint8 and f.shape == (h, w, 3) for f in frames)
    assert not np.array_equal(frames[0], frames[1])  # two different episodes
    venv.render_env = 2
    with pytest.raises(ValueError, match="render_env"):
        venv.render()


def test_batch_split_over_two_devices_matches_one():
    """Sharded over two host devices (as under `optdrive bench`): the same numbers."""
    code = textwrap.dedent(
        """
        import numpy as np, jax
        from optdrive.gym_vector import HighwayVectorEnv
        from optdrive.sim import EnvParams
        assert jax.local_device_count() == 2
        outs = []
        for dev in (1, 2):
            v = HighwayVectorEnv(4, devices=dev, params=EnvParams(max_steps=3))
            assert v.devices_used == dev
            o = [v.reset(seed=2)[0]]
            for _ in range(4):
                o.append(v.step(np.full((4, 2), 0.5, np.float32))[0])
            outs.append(np.stack(o))
        np.testing.assert_allclose(outs[0], outs[1], rtol=1e-5, atol=1e-5)
        print("ok")
        """
    )
    env = dict(os.environ)
    env["XLA_FLAGS"] = (
        env.get("XLA_FLAGS", "") + " --xla_force_host_platform_device_count=2"
    ).strip()
    src = os.path.join(os.path.dirname(__file__), "..", "src")
    env["PYTHONPATH"] = os.pathsep.join([os.path.abspath(src), env.get("PYTHONPATH", "")])
    res = subprocess.run(
        [sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=600
    )
    assert res.returncode == 0 and "ok" in res.stdout, res.stderr[-3000:]


def test_bench_sim_vector_json():
    """`optdrive bench sim --vector --json`: one JSON object, the batch over the cores."""
    cmd = [sys.executable, "-m", "optdrive.cli", "bench", "sim", "--vector", "--batch", "4"]
    env = {k: v for k, v in os.environ.items() if k != "XLA_FLAGS"}
    src = os.path.join(os.path.dirname(__file__), "..", "src")
    env["PYTHONPATH"] = os.pathsep.join([os.path.abspath(src), env.get("PYTHONPATH", "")])
    res = subprocess.run(
        [*cmd, "--steps", "3", "--repeats", "1", "--json"],
        capture_output=True,
        text=True,
        env=env,
        timeout=600,
    )
    assert res.returncode == 0, res.stderr[-3000:]
    out = json.loads(res.stdout.strip().splitlines()[-1])
    assert out["benchmark"] == "sim_vector" and out["batch"] == 4 and out["finite"]
    cores = os.cpu_count() or 1
    assert out["env_steps_per_s"] > 0
    assert out["devices_used"] == max(d for d in range(1, cores + 1) if 4 % d == 0)
    from optdrive.bench.sim import SimBench, run_sim_bench

    with pytest.raises(ValueError, match="--gym and --vector"):
        run_sim_bench(SimBench(gym=True, vector=True))
