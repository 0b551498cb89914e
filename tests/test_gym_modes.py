"""Gymnasium: every hierarchy mode passes check_env, exposes masks and overrides."""

import gymnasium
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import optdrive  # noqa: F401

SPACES = {
    "continuous": gymnasium.spaces.Box,
    "options": gymnasium.spaces.Discrete,
    "combined": gymnasium.spaces.Discrete,
    "hybrid": gymnasium.spaces.Tuple,
}


# continuous in the fast tier; the others (one compile each) slow
FAST = ("continuous",)


@pytest.mark.parametrize(
    "mode", [m if m in FAST else pytest.param(m, marks=pytest.mark.slow) for m in sorted(SPACES)]
)
def test_check_env_every_mode(mode):
    env = gymnasium.make("optdrive/Highway-v0", mode=mode)
    assert isinstance(env.action_space, SPACES[mode])
    check_env(env.unwrapped, skip_render_check=True)
    obs, info = env.reset(seed=3)
    mask = env.unwrapped.action_masks()
    n = {"continuous": 1, "options": 6, "combined": 16, "hybrid": 4}[mode]
    assert mask.dtype == bool and mask.shape == (n,) and mask.any()
    for _ in range(20):
        action = env.action_space.sample()
        obs, r, term, trunc, info = env.step(action)
        assert np.all(np.isfinite(obs)) and not term
        if mode != "continuous":
            assert info["action_mask"].shape == (n,)
            assert "active_options" in info and "termination_reason" in info
    env.close()


@pytest.mark.slow  # compiles the options-mode env
def test_options_mode_override_flag_and_bad_choices():
    env = gymnasium.make("optdrive/Highway-v0", mode="options").unwrapped
    env.reset(seed=0)
    mask = env.action_masks()
    running = [o for o in (2, 3) if mask[o]]  # a velocity change lasts several steps
    assert running, "no velocity change available at the start"
    _, _, _, _, info = env.step(running[0])
    assert not info["option_overridden"] and int(info["active_options"][0]) == running[0]
    mask = env.action_masks()
    assert mask.sum() == 1 and mask[running[0]]  # only the running option is open
    other = (running[0] + 3) % 6
    _, _, _, _, info = env.step(other)
    assert info["option_overridden"] and int(info["active_options"][0]) == running[0]
    for bad in (6, -1, 2.5, np.array([1, 2])):
        with pytest.raises(ValueError, match="action"):
            env.step(bad)


@pytest.mark.slow  # compiles the hybrid-mode env
def test_hybrid_mode_bad_actions():
    env = gymnasium.make("optdrive/Highway-v0", mode="hybrid").unwrapped
    env.reset(seed=0)
    env.step((np.array([0.2], np.float32), 1))
    for bad in ((np.array([np.nan], np.float32), 1), (np.array([0.1], np.float32), 7), 3):
        with pytest.raises(ValueError, match="action"):
            env.step(bad)


def test_unknown_mode():
    with pytest.raises(ValueError, match="mode"):
        gymnasium.make("optdrive/Highway-v0", mode="teleport")
