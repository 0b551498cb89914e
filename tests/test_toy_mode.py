"""A fifth way to drive is one registered Mode (plus its learner): the hierarchy, the
rollout loop and both Gymnasium adapters drive it without a change of their own."""

from dataclasses import dataclass
from typing import ClassVar

import gymnasium
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from optdrive.agents.config import AgentConfig
from optdrive.agents.options_dqn import OptionsDQN
from optdrive.agents.registry import LEARNERS, make_learner, register_learner
from optdrive.gym_vector import HighwayVectorEnv
from optdrive.options import core
from optdrive.options.core import LATERAL, OPTION_NAMES
from optdrive.options.hierarchy import HierarchicalEnv
from optdrive.options.modes import MODES, Mode, choose, open_choices, register_mode
from optdrive.rollout.core import rollout
from optdrive.rollout.policy import RandomPolicy
from optdrive.sim.config import EnvParams, SimConfig
from optdrive.sim.env import Env

_LAT = np.array(LATERAL, np.int32)


@dataclass(frozen=True)
class LateralOnly(Mode):
    """A toy mode: the master picks only the lateral option; the speed is held by the
    maintain option's reference."""

    choice_label: ClassVar[str] = "lateral option"

    @property
    def choice_names(self):
        return tuple(OPTION_NAMES[o] for o in LATERAL)

    def mask(self, st, active):
        return open_choices(st, active[1], _LAT)[0]

    def low_level(self, refs, active, action):
        od, over, why = choose(refs.status, active[1], _LAT, jnp.asarray(action, jnp.int32))
        active = jnp.stack([jnp.full((), core.M, jnp.int32), od])
        info = {"option_overridden": over, "termination_reason": jnp.stack([jnp.int32(0), why])}
        return refs.action(refs.dv[core.M], refs.dd[od]), active, info

    def master(self, a_cont, a_disc):
        return a_disc


TOY = LateralOnly("lateral_only", 0, len(LATERAL), LATERAL)


@pytest.fixture
def toy():
    register_mode(TOY)
    register_learner(TOY, OptionsDQN)
    yield TOY
    del MODES[TOY.name], LEARNERS[TOY.name]


def test_register_mode_refuses_another_mode_under_a_taken_name():
    with pytest.raises(ValueError, match="hybrid"):
        register_mode(LateralOnly("hybrid", 0, 4, LATERAL))
    with pytest.raises(TypeError, match="Mode"):
        register_mode("lateral_only")


@pytest.mark.slow  # compiles the toy mode's env programs (rollout, single and vector env)
def test_a_registered_toy_mode_drives_through_rollout_and_gymnasium(toy):
    params = EnvParams(max_steps=200)
    he = HierarchicalEnv(Env(SimConfig(), params), "lateral_only")
    assert he.mode is toy
    traj = rollout(he, RandomPolicy("lateral_only"), jax.random.key(0), 120)
    assert (np.asarray(traj.lon) == core.M).all()  # the toy's longitudinal option
    assert set(np.unique(np.asarray(traj.lat))) <= set(LATERAL)
    assert not np.asarray(traj.overridden).any()  # the random master picks open choices
    assert not np.asarray(traj.collision).any()
    assert np.ptp(np.asarray(traj.d)) > 1.0  # its lane changes move the ego

    env = gymnasium.make("optdrive/Highway-v0", mode="lateral_only").unwrapped
    assert env.mode is toy and env.action_space == gymnasium.spaces.Discrete(4)
    env.reset(seed=0)
    rng = np.random.default_rng(0)
    for _ in range(20):
        mask = env.action_masks()
        assert mask.shape == (4,) and mask.any()
        _, _, term, _, info = env.step(int(rng.choice(np.flatnonzero(mask))))
        assert not term and not info["option_overridden"]
    with pytest.raises(ValueError, match=r"\[0, 4\)"):
        env.step(4)

    venv = HighwayVectorEnv(2, mode=toy)
    venv.reset(seed=0)
    choice = np.array([int(np.flatnonzero(m)[0]) for m in venv.action_masks()])
    obs, rewards, *_ = venv.step(choice)
    assert obs.shape == (2, env.observation_space.shape[0]) and np.isfinite(rewards).all()

    learner = make_learner("lateral_only", AgentConfig(), env.observation_space.shape[0])
    assert learner.mode is toy and learner.n_choices == 4
