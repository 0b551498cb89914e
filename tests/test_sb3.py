"""The SB3 adapter (`optdrive.sb3.SB3VecEnv`): SB3's VecEnv API over `HighwayVectorEnv`,
ended episodes' last observations and time limits, seeding, masks; the same steps as
SB3's own DummyVecEnv over single `HighwayEnv`s (slow), and SB3 algorithms training on it
(slow)."""

import subprocess
import sys

import numpy as np
import pytest

pytest.importorskip("stable_baselines3")

from stable_baselines3.common.vec_env import (  # noqa: E402
    DummyVecEnv,
    VecCheckNan,
    VecEnv,
    VecMonitor,
)

from optdrive.gym import HighwayEnv  # noqa: E402
from optdrive.gym_vector import HighwayVectorEnv  # noqa: E402
from optdrive.sb3 import SB3VecEnv, make_vec_env  # noqa: E402
from optdrive.sim import EnvParams  # noqa: E402

B = 3
SHORT = EnvParams(max_steps=5)  # every episode truncates at step 5
# no safety layer, dense traffic, full throttle: collisions end episodes (terminated)
CRASHY = EnvParams(max_steps=300, safety_layer=0.0, density_min=8.0, density_max=8.0)
TOL = dict(rtol=1e-5, atol=1e-5)  # vmapped and unbatched programs round differently


@pytest.fixture(scope="module")
def pair():
    """The adapter and a bare vector env of the same (compiled once) program."""
    venv = SB3VecEnv(HighwayVectorEnv(B, params=SHORT))
    bare = HighwayVectorEnv(B, params=SHORT)
    yield venv, bare
    venv.close()
    bare.close()


def _actions(rng, b=B, throttle=None):
    a = rng.uniform(-1, 1, (b, 2)).astype(np.float32)
    if throttle is not None:
        a[:, 0] = throttle
    return a


def _step(venv, actions):
    venv.step_async(actions)
    return venv.step_wait()


def test_importing_optdrive_does_not_import_sb3():
    code = (
        "import sys, optdrive, optdrive.gym_vector, optdrive.benchmark\n"
        "print(sorted(m for m in sys.modules if m.split('.')[0] in "
        "('stable_baselines3', 'sb3_contrib', 'torch')))"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]", out.stdout


def test_the_adapter_speaks_sb3s_vec_env_api(pair):
    venv, bare = pair
    assert isinstance(venv, VecEnv) and venv.num_envs == B
    assert venv.observation_space == bare.single_observation_space  # one env's, as SB3 wants
    assert venv.action_space == bare.single_action_space
    assert venv.get_attr("render_mode") == [None] * B and venv.render_mode is None
    assert venv.has_attr("action_masks") and not venv.has_attr("no_such_attribute")
    assert venv.get_attr("mode", indices=[1]) == [bare.mode]
    assert venv.env_is_wrapped(VecMonitor) == [False] * B
    venv.set_attr("render_env", 2)
    assert venv.venv.render_env == 2
    venv.set_attr("render_env", 0)
    with pytest.raises(ValueError, match=r"set_attr\('render_env'\): indices=\[1\]"):
        venv.set_attr("render_env", 1, indices=[1])
    # SB3's own wrappers over it: NaN checks, and episode statistics at every episode end
    mon = VecMonitor(VecCheckNan(venv, raise_exception=True))
    mon.seed(0)
    obs = mon.reset()
    assert obs.shape == (B, venv.venv.sim.obs_size) and obs.dtype == np.float32
    rng, total = np.random.default_rng(0), np.zeros(B)
    for t in range(SHORT.max_steps):
        obs, rewards, dones, infos = _step(mon, _actions(rng))
        assert rewards.shape == (B,) and dones.dtype == bool and len(infos) == B
        total += rewards
        assert dones.all() == (t == SHORT.max_steps - 1)
    for i, info in enumerate(infos):
        assert info["episode"]["l"] == SHORT.max_steps
        assert info["episode"]["r"] == pytest.approx(total[i], rel=1e-5)
    # continuous: no choice to mask, one True per env as sb3-contrib reads masks
    masks = venv.env_method("action_masks")
    assert len(masks) == B and all(m.tolist() == [True] for m in masks)


def test_an_ended_episode_reports_its_last_observation(pair):
    """At the step limit: terminal_observation is the vector env's final_obs (not the
    next episode's first obs), TimeLimit.truncated is set, the info is the last step's and
    reset_infos the new episode's."""
    venv, bare = pair
    venv.seed(7)
    obs = venv.reset()
    obs_b, _ = bare.reset(seed=7)
    np.testing.assert_array_equal(obs, obs_b)
    assert [r["t"] for r in venv.reset_infos] == [0] * B
    rng = np.random.default_rng(1)
    for _ in range(SHORT.max_steps):
        a = _actions(rng)
        obs, rewards, dones, infos = _step(venv, a)
        obs_b, r_b, term_b, trunc_b, info_b = bare.step(a)
        np.testing.assert_array_equal(obs, obs_b)
        np.testing.assert_array_equal(rewards, r_b.astype(np.float32))
        np.testing.assert_array_equal(dones, term_b | trunc_b)
        assert [i["TimeLimit.truncated"] for i in infos] == (trunc_b & ~term_b).tolist()
    assert dones.all() and trunc_b.all()
    for i, info in enumerate(infos):
        np.testing.assert_array_equal(info["terminal_observation"], info_b["final_obs"][i])
        assert not np.allclose(info["terminal_observation"], obs[i])  # obs[i]: a reset
        assert info["t"] == SHORT.max_steps and info["TimeLimit.truncated"] is True
        assert venv.reset_infos[i]["t"] == 0
    # the next step of the new episode carries no terminal observation
    _, _, dones, infos = _step(venv, _actions(rng))
    assert not dones.any() and not any("terminal_observation" in i for i in infos)


def test_a_collision_is_terminated_not_truncated(pair):
    venv, bare = pair
    venv.seed(0)
    venv.set_options({"params": CRASHY})
    venv.reset()
    bare.reset(seed=0, options={"params": CRASHY})
    rng = np.random.default_rng(2)
    for _ in range(CRASHY.max_steps):
        a = _actions(rng, throttle=1.0)
        _, _, dones, infos = _step(venv, a)
        _, _, term_b, _, info_b = bare.step(a)
        if term_b.any():
            break
    assert term_b.any(), "no collision: the test drives no episode into one"
    for i in np.flatnonzero(term_b):
        assert dones[i] and infos[i]["TimeLimit.truncated"] is False
        assert infos[i]["collision"]
        np.testing.assert_array_equal(infos[i]["terminal_observation"], info_b["final_obs"][i])
    venv.set_options({"params": SHORT})
    venv.reset()
    bare.reset(options={"params": SHORT})


def test_the_same_seed_gives_the_same_episodes(pair):
    venv, _ = pair

    def drive(seed):
        venv.seed(seed)
        out = [venv.reset()]
        rng = np.random.default_rng(0)
        for _ in range(SHORT.max_steps + 2):  # across an autoreset
            obs, rewards, dones, infos = _step(venv, _actions(rng))
            out += [obs, rewards, dones]
            out += [i["terminal_observation"] for i in infos if "terminal_observation" in i]
        return out

    first, again, other = drive(3), drive(3), drive(4)
    assert len(first) == len(again)
    for x, y in zip(first, again, strict=True):
        np.testing.assert_array_equal(x, y)
    assert not np.array_equal(first[0], other[0])
    # seed s gives env i the seed s + i: env 1 of seed 3 is env 0 of seed 4
    np.testing.assert_array_equal(first[0][1], other[0][0])


def test_bad_input_is_a_clear_error(pair):
    venv, _ = pair
    with pytest.raises(ValueError, match="venv=object: must be an optdrive HighwayVectorEnv"):
        SB3VecEnv(object())
    with pytest.raises(ValueError, match="options: one dict for all 3 envs"):
        venv.set_options([{}] * B)
    with pytest.raises(ValueError, match="seed='1': must be None or an integer"):
        venv.seed("1")
    with pytest.raises(ValueError, match="env_method\\('reset'\\): indices=0"):
        venv.env_method("reset", indices=0)
    with pytest.raises(RuntimeError, match="call step_async"):
        venv.step_wait()
    with pytest.raises(ValueError, match="of env 1: must be finite"):
        _step(venv, np.array([[0, 0], [np.nan, 0], [0, 0]], np.float32))


# ---- slow: programs of their own (the single env, other modes) and training --------------
@pytest.mark.slow
def test_the_adapter_steps_as_sb3s_dummy_vec_env_over_single_envs():
    """SB3's reference VecEnv over B single HighwayEnvs (each passing SB3's env checker)
    gives the same observations, rewards, dones and infos, across staggered autoresets."""
    from stable_baselines3.common.env_checker import check_env

    check_env(HighwayEnv(params=SHORT))
    params = CRASHY.replace(max_steps=40)
    venv = SB3VecEnv(HighwayVectorEnv(B, params=params))
    ref = DummyVecEnv([lambda: HighwayEnv(params=params) for _ in range(B)])
    venv.seed(5)
    ref.seed(5)
    np.testing.assert_allclose(venv.reset(), ref.reset(), **TOL)
    assert [set(i) for i in venv.reset_infos] == [set(i) for i in ref.reset_infos]
    rng, ended, partial = np.random.default_rng(0), 0, 0
    for t in range(2 * params.max_steps + 5):
        a = _actions(rng, throttle=1.0)
        obs, rewards, dones, infos = _step(venv, a)
        obs_r, rewards_r, dones_r, infos_r = _step(ref, a)
        np.testing.assert_allclose(obs, obs_r, **TOL, err_msg=f"obs at {t}")
        np.testing.assert_allclose(rewards, rewards_r, **TOL, err_msg=f"rewards at {t}")
        np.testing.assert_array_equal(dones, dones_r, err_msg=f"dones at {t}")
        for i, (got, want) in enumerate(zip(infos, infos_r, strict=True)):
            assert set(got) == set(want), (t, i, set(got) ^ set(want))
            for k, w in want.items():
                np.testing.assert_allclose(
                    np.asarray(got[k], np.float64), np.asarray(w, np.float64), **TOL,
                    err_msg=f"infos[{i}][{k!r}] at {t}",
                )  # fmt: skip
        for i in np.flatnonzero(dones):
            assert set(venv.reset_infos[i]) == set(ref.reset_infos[i])
            assert venv.reset_infos[i]["t"] == ref.reset_infos[i]["t"] == 0
        ended += dones.any()
        partial += 0 < dones.sum() < B
    assert ended >= 2 and partial > 0  # collisions and time limits, not all at once
    venv.close()


@pytest.mark.slow
def test_masks_pass_through_to_maskable_ppo(tmp_path):
    """options mode: action_masks(), env_method('action_masks') and infos' action_mask are
    the vector env's masks of the observation returned (after an autoreset too), and
    sb3-contrib's MaskablePPO trains and predicts on the adapter."""
    pytest.importorskip("sb3_contrib")
    from sb3_contrib import MaskablePPO
    from sb3_contrib.common.maskable.utils import get_action_masks, is_masking_supported

    venv = make_vec_env(2, mode="options", params=SHORT)
    assert venv.action_space.n == 6 and is_masking_supported(venv)
    venv.seed(0)
    venv.reset()
    assert [m.shape for m in venv.env_method("action_masks")] == [(6,), (6,)]
    assert np.array_equal([r["action_mask"] for r in venv.reset_infos], venv.action_masks())
    rng = np.random.default_rng(0)
    for t in range(SHORT.max_steps + 1):
        masks = get_action_masks(venv)
        np.testing.assert_array_equal(masks, venv.venv.action_masks())
        a = np.array([rng.choice(np.flatnonzero(m)) for m in masks])
        _, _, dones, infos = _step(venv, a)
        now = venv.action_masks()
        for i, info in enumerate(infos):
            np.testing.assert_array_equal(info["action_mask"], now[i], err_msg=f"step {t}")
    assert t == SHORT.max_steps and dones.sum() == 0  # stepped past the autoreset at step 5
    model = MaskablePPO("MlpPolicy", venv, n_steps=16, batch_size=16, n_epochs=1, seed=0)
    model.learn(32)
    model.save(tmp_path / "masked.zip")
    loaded = MaskablePPO.load(tmp_path / "masked.zip")
    obs = venv.reset()
    a, _ = loaded.predict(obs, action_masks=venv.action_masks(), deterministic=True)
    assert venv.action_masks()[np.arange(2), a].all()  # a masked policy picks open choices
    venv.close()
