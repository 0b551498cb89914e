"""The tests' keys: one derivation (`units.sweep_test_keys`), used by every test unit."""

import jax
import numpy as np
import pytest

from optdrive.experiments import budget_sweep, sweep_test_keys, units


@pytest.mark.parametrize("seed", [0, 1, 7])
def test_the_tests_keys_are_the_two_halves_of_the_test_seeds_key(seed):
    k_over, k_dens = sweep_test_keys(seed)
    want = jax.random.split(jax.random.PRNGKey(seed))  # as the test units always derived them
    np.testing.assert_array_equal(np.asarray(k_over), np.asarray(want[0]))
    np.testing.assert_array_equal(np.asarray(k_dens), np.asarray(want[1]))


def test_a_test_unit_takes_its_keys_from_sweep_test_keys(monkeypatch, tmp_path):
    class Taken(Exception):
        pass

    def spy(seed):
        raise Taken(seed)

    monkeypatch.setattr(units, "sweep_test_keys", spy)
    sw = budget_sweep("quick")
    with pytest.raises(Taken) as e:  # before any env is built
        units._run_tests(tmp_path, sw, "x", None, None, None, None, None)
    assert e.value.args == (sw.test_seed,)
