"""research.reproduce_collision on the archived parameters, at a tiny budget."""

import numpy as np
import pytest

from research.reproduce_collision import main


@pytest.mark.slow  # compiles an evaluation of the continuous mode (50 vehicles)
def test_one_seed_of_the_archived_evaluation_drives_without_collision(capsys):
    res = main(["--seed", "9", "--episodes", "1", "--steps", "20"])
    assert res["seeds"] == [9] and res["collisions"] == []
    m = res["metrics"]
    assert m["steps"].shape == (1, 1) and float(m["steps"][0, 0]) == 20.0
    assert int(m["bound_violations"][0, 0]) == 0
    assert 0.0 < float(m["reward_mean"][0, 0]) <= 1.0 and np.isfinite(m["speed_mean"]).all()
    assert capsys.readouterr().out.startswith("(seed, episode) with an ego collision: []")
