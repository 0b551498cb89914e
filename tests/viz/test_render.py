"""Frames, videos and rollouts."""

import importlib.util

import imageio.v3 as iio
import jax
import numpy as np
import pytest

import optdrive
from optdrive.options.hierarchy import HierarchicalEnv
from optdrive.rollout import fixed_policy, rollout
from optdrive.rollout.metrics import episode_metrics
from optdrive.viz import render_frame, render_rollout, write_video

pytestmark = pytest.mark.slow  # compiles rollouts and renders them

STEPS = 60


@pytest.fixture(scope="module")
def env():
    return optdrive.make()


def drive(env, policy, key, steps=STEPS):
    he = HierarchicalEnv(env, "continuous")
    run = jax.jit(lambda k: rollout(he, fixed_policy(policy, env), k, steps, keep_states=True))
    return jax.device_get(run(key))


@pytest.fixture(scope="module")
def idm_run(env):
    return drive(env, "idm", jax.random.key(0))


def _at(states, i):
    return jax.tree_util.tree_map(lambda a: a[i], states)


def test_render_frame_shape_and_content(env, idm_run):
    states, rewards = idm_run.states, idm_run.reward
    frame = render_frame(env, _at(states, 10), info={"reward": float(rewards[10])})
    assert frame.dtype == np.uint8 and frame.shape == (320, 640, 3)
    assert frame.std() > 5.0 and len(np.unique(frame.reshape(-1, 3), axis=0)) > 10
    small = render_frame(env, _at(states, 10), width_m=60.0, size=(200, 100))
    assert small.shape == (100, 200, 3)
    assert not np.array_equal(frame, render_frame(env, _at(states, 50)))


def test_render_frame_rejects_a_batch(env, idm_run):
    with pytest.raises(ValueError, match="one environment"):
        render_frame(env, idm_run.states)


def test_write_gif_roundtrip_and_no_temp_file(env, idm_run, tmp_path):
    states = idm_run.states
    frames = [render_frame(env, _at(states, i), size=(160, 80)) for i in range(0, 50, 10)]
    path = write_video(frames, tmp_path / "clip.gif", fps=10)
    back = iio.imread(path, index=None)
    assert back.shape[0] == 5 and back.shape[1:3] == (80, 160)
    assert [p.name for p in tmp_path.iterdir()] == ["clip.gif"]


def test_write_video_errors_leave_no_file(tmp_path):
    good = np.zeros((16, 16, 3), np.uint8)
    with pytest.raises(ValueError, match="extension"):
        write_video([good], tmp_path / "clip.avi")
    with pytest.raises(ValueError, match="uint8"):
        write_video([good, good.astype(np.float32)], tmp_path / "clip.gif")
    with pytest.raises(ValueError, match="no frames"):
        write_video([], tmp_path / "clip.gif")
    assert list(tmp_path.iterdir()) == []


def test_mp4_without_ffmpeg_says_what_to_install(tmp_path, monkeypatch):
    real = importlib.util.find_spec
    monkeypatch.setattr(
        importlib.util,
        "find_spec",
        lambda name, *a: None if name == "imageio_ffmpeg" else real(name, *a),
    )
    with pytest.raises(ImportError, match=r"optdrive\[video\]"):
        write_video([np.zeros((16, 16, 3), np.uint8)], tmp_path / "clip.mp4")
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize("policy", ["idm", "random", "zero"])
def test_rollout_metrics_are_finite(env, idm_run, policy):
    tr = idm_run if policy == "idm" else drive(env, policy, jax.random.key(1))
    assert tr.reward.shape == (STEPS,) and tr.states.s.shape == (STEPS, env.config.n_vehicles)
    m = {k: np.asarray(v).item() for k, v in episode_metrics(tr, env.road, 0.1, 150.0).items()}
    finite = {k: v for k, v in m.items() if k != "following_distance"}
    assert all(np.isfinite(v) for v in finite.values()), m
    assert 1 <= m["steps"] <= STEPS
    if not m["collisions"]:
        assert m["steps"] == STEPS
    assert 0.0 < m["speed_mean"] < 45.0


def test_fixed_policies_reject_bad_names_and_modes(env):
    with pytest.raises(ValueError, match="policy"):
        fixed_policy("greedy", env)
    with pytest.raises(ValueError, match="mode"):
        fixed_policy("idm", env, "options")


def test_render_rollout_writes_gif(env, idm_run, tmp_path):
    path = render_rollout(env, idm_run, tmp_path / "idm.gif", every=15, size=(160, 80))
    assert iio.imread(path, index=None).shape[0] == STEPS // 15
    assert [p.name for p in tmp_path.iterdir()] == ["idm.gif"]


def test_render_rollout_needs_states(env, idm_run, tmp_path):
    with pytest.raises(ValueError, match="keep_states"):
        render_rollout(env, idm_run.replace(states=None), tmp_path / "x.gif")


def test_video_gets_the_usual_permissions(tmp_path):
    import os
    import stat

    import numpy as np

    from optdrive.viz.video import write_video

    frames = [np.full((8, 8, 3), i * 40, np.uint8) for i in range(3)]
    path = write_video(frames, tmp_path / "p.gif", fps=5)
    umask = os.umask(0)
    os.umask(umask)
    assert stat.S_IMODE(os.stat(path).st_mode) == 0o666 & ~umask
