"""The tests' rollouts (experiments.drive): XLA's compile-speed options change how a test
program is compiled, not what it computes."""

import numpy as np
import pytest

from optdrive.experiments import drive
from optdrive.rollout import IDMPolicy
from optdrive.runtime.xla import COMPILE_SPEED
from optdrive.sim.config import EnvParams, SimConfig

pytestmark = pytest.mark.slow  # compiles the density program twice


def test_compile_speed_options_give_the_same_trajectories():
    import jax

    sim = drive.density_sim(SimConfig(n_vehicles=12), (2.0, 6.0))
    he = drive.scenario_env(sim, EnvParams(density_min=2.0, density_max=6.0), "continuous")
    key = jax.random.PRNGKey(3)
    runs = [
        drive.trace_densities(he, IDMPolicy(he.env), (2.0, 6.0), 80, 2, key, None, opts)
        for opts in (None, COMPILE_SPEED)
    ]
    assert runs[0].reward.shape == (2, 2, 80)
    for field in ("alive", "collision", "lon", "lat"):
        np.testing.assert_array_equal(getattr(runs[0], field), getattr(runs[1], field))
    for field in ("reward", "v", "d", "gap"):
        np.testing.assert_allclose(getattr(runs[0], field), getattr(runs[1], field), atol=1e-4)
    assert np.ptp(runs[0].v) > 0.1  # the traffic moved
