"""The registry of the four action interfaces, and the learners registered beside it."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import optdrive
from optdrive.agents.config import AgentConfig
from optdrive.agents.registry import LEARNERS, make_learner
from optdrive.options.hierarchy import HierarchicalEnv
from optdrive.options.modes import MODES, combined_index, combined_pair, get_mode

ENV = optdrive.make()


@pytest.mark.parametrize("name", list(MODES))
def test_a_mode_agrees_with_its_hierarchy_and_its_learner(name):
    mode = MODES[name]
    _, hs = HierarchicalEnv(ENV, name).reset(jax.random.PRNGKey(0))
    assert hs.mask.shape == (mode.n_choices,)
    learner = make_learner(name, AgentConfig(), ENV.obs_size)
    assert (learner.cont_dim, learner.n_choices) == (mode.cont_dim, mode.n_choices)
    # a stored pair -> master action -> the same pair
    pair = (jnp.linspace(-0.5, 0.5, mode.cont_dim), jnp.int32(mode.n_choices - 1))
    back = mode.pair(mode.master(*pair))
    np.testing.assert_allclose(np.asarray(back[0]), np.asarray(pair[0]))
    if mode.discrete:
        assert int(back[1]) == mode.n_choices - 1


@pytest.mark.parametrize("name", ["options", "combined", "hybrid"])
def test_random_master_picks_only_open_choices(name):
    mode = MODES[name]
    mask = jnp.zeros(mode.n_choices, bool).at[1].set(True).at[mode.n_choices - 1].set(True)
    keys = jax.random.split(jax.random.PRNGKey(0), 200)
    picks = jax.vmap(lambda k: mode.pair(mode.random(k, mask))[1])(keys)
    assert set(np.asarray(picks).tolist()) == {1, mode.n_choices - 1}


def test_combined_index_round_trip_and_registry_errors():
    a = jnp.arange(16)
    i_v, i_d = combined_pair(a)
    np.testing.assert_array_equal(np.asarray(combined_index(i_v, i_d)), np.arange(16))
    assert tuple(LEARNERS) == tuple(MODES)
    with pytest.raises(ValueError, match="mode='bogus'"):
        get_mode("bogus")
    with pytest.raises(ValueError, match="bogus"):
        HierarchicalEnv(ENV, "bogus")
