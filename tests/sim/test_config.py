"""sim/config.py's helpers for one traffic density and its range check (no compilation)."""

import pytest

from optdrive.sim.config import (
    EnvParams,
    SimConfig,
    at_density,
    check_density_range,
    density_for_vehicles,
    fixed_density,
    max_vehicles_for_density,
    sized_for,
)


def test_at_density_sizes_the_arrays_and_fixes_the_density():
    config, params = SimConfig(n_vehicles=2, road="hwsim"), EnvParams(w_v=2.0)
    sim, p = at_density(config, params, 12.0)
    assert sim == sized_for(config, [12.0]) and sim.n_vehicles > 2
    assert (p.density_min, p.density_max, p.w_v) == (12.0, 12.0, 2.0)
    assert fixed_density(params, 12.0) == p
    # a config larger already keeps its size
    assert at_density(SimConfig(n_vehicles=50), params, 1.0)[0].n_vehicles == 50


@pytest.mark.parametrize("road", ["circuit", "hwsim", "straight"])
@pytest.mark.parametrize("vehicles", [1, 2, 17, 50])
def test_density_for_vehicles_inverts_the_sizing(road, vehicles):
    config = SimConfig(n_vehicles=vehicles, road=road)
    x = density_for_vehicles(config, vehicles)
    assert max_vehicles_for_density(config, x) == vehicles
    assert at_density(config, EnvParams(), x)[0] == config


@pytest.mark.parametrize(
    "lo, hi, owner, match",
    [
        (-1.0, 3.0, "", r"^density_min=-1\.0: a density must be >= 0"),
        (1.0, -2.0, "", r"^density_max=-2\.0: a density must be >= 0"),
        (5.0, 4.0, "env.", r"^env\.density_min=5\.0: must be <= env\.density_max=4\.0"),
        (None, -2.0, "", r"^density_max=-2\.0"),
    ],
)
def test_density_range_check_names_the_field(lo, hi, owner, match):
    with pytest.raises(ValueError, match=match):
        check_density_range(lo, hi, owner)


def test_density_range_check_accepts_a_range_and_unknown_ends():
    for lo, hi in [(0.0, 0.0), (3.0, 8.0), (None, None), (2.0, None)]:
        check_density_range(lo, hi)
