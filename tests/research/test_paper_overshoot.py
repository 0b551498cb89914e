"""research.paper_overshoot on a sweep's test traces."""

import numpy as np
import pytest

from optdrive.experiments.units import load_sweep
from optdrive.sim.road import make_road
from research.paper_overshoot import main


@pytest.mark.slow  # the sweep fixture compiles the IDM/MOBIL test unit's rollouts
def test_it_finds_the_lane_change_that_overshoots(idm_test_sweep, tmp_path, capsys):
    """In the test traces, episode 1 at the second density gets a lane change to the left
    that reaches the new centre at step 12 and goes on 0.3 m past it before settling: the
    one change found, with its trace around the arrival."""
    sweep = tmp_path / "sweep"
    (sweep / "tests").mkdir(parents=True)
    (sweep / "sweep.json").write_bytes((idm_test_sweep / "sweep.json").read_bytes())
    road = make_road(load_sweep(sweep).train.sim)
    c0, c1 = float(road.lane_center(0)), float(road.lane_center(1))
    with np.load(idm_test_sweep / "tests" / "idm.npz") as z:
        traces = dict(z)
    d = traces["density/d"].copy()  # (D, E, T)
    path = np.full(d.shape[-1], c1)
    path[:5] = c0
    path[5:13] = np.linspace(c0, c1, 9)[1:]  # arrives at step 12
    path[13:18] = c1 + np.array([0.1, 0.2, 0.3, 0.2, 0.1])  # then 0.3 m past the centre
    d[1, 1] = path
    traces["density/d"] = d
    np.savez(sweep / "tests" / "idm.npz", **traces)
    found = [f for f in main([str(sweep), "--setups", "idm"]) if f["episode"] == 1]
    assert [(f["density"], f["arrival"]) for f in found if f["density"] == 5.0] == [(5.0, 12)]
    (f,) = [f for f in found if f["density"] == 5.0]
    assert f["overshoot"] == pytest.approx(0.3, abs=1e-5) and f["direction"] == 1.0
    out = capsys.readouterr().out
    assert "idm at 5 veh/km/lane, episode 1, arrival at step 12" in out
    assert "  step 0: d " in out and "  step 27: d " in out  # every 0.3 s around it
