"""The diagnosis's scripted drivers and lane-change reasons (issue 17)."""

import jax
import numpy as np
import pytest

from optdrive.experiments.diagnose import REASONS, _runner, _summary, lane_change_reasons
from optdrive.options.hierarchy import HierarchicalEnv
from optdrive.sim import SimConfig
from optdrive.sim.env import Env

OT = Env(SimConfig(scenario="overtaking", n_vehicles=4))
HE = HierarchicalEnv(OT, "options")


def test_scripted_overtake_passes_the_slow_car_returns_right_and_beats_following():
    keys = jax.random.split(jax.random.PRNGKey(0), 2)
    params = OT.default_params
    follow = jax.device_get(_runner(HE, "follow", 400, 0.99)(keys, params))
    over = jax.device_get(_runner(HE, "overtake", 400, 0.99)(keys, params))
    assert (follow["lane"] == 0).all()  # following never leaves the right lane
    assert (over["lane"].max(axis=1) == 1).all() and (over["lane"][:, -1] == 0).all()
    f, o = _summary(follow), _summary(over)
    assert f["collisions"] == 0 and o["collisions"] == 0
    assert o["return_mean"] > f["return_mean"]


def test_lane_change_reasons_name_the_speed_bound_behind_a_close_slow_leader():
    """At the benchmark's start (80 m behind the 20 m/s car at 30 m/s) the ego must brake:
    lane_left fails on the speed bound now (v_T = v), lane_right has no lane."""
    _, hs = HE.reset(jax.random.PRNGKey(0), OT.default_params)
    sim = hs.sim
    moved = sim.replace(s=sim.s.at[1].set(40.0))  # 40 m ahead: the bound says brake
    hs = hs.replace(sim=OT.with_bounds(moved, OT.default_params))
    hs = hs.replace(status=HE._status(hs.sim, OT.default_params))
    assert float(hs.sim.bounds[1]) < 0.0
    why = np.asarray(lane_change_reasons(HE, hs))
    assert REASONS[why[0]] == "speed_now" and REASONS[why[1]] == "no_lane"


@pytest.mark.slow  # trains a run first (66 s on 2 busy cores)
def test_training_runs_section_reads_lane_changes_and_lateral_q(tmp_path):
    """Section 4 on a tiny options run: counts per seed agree with episodes.csv, one row
    of Q-values (seeds x e, m, ll, lr) per evaluated episode."""
    from optdrive.experiments.diagnose import lane_changes_in_training, lateral_q
    from optdrive.train.logs import read_csv
    from optdrive.train.run import train_run
    from tests.train.conftest import tiny

    out = tmp_path / "run"
    train_run(tiny("options"), out, progress=False)
    lc = lane_changes_in_training(out)
    rows = read_csv(out / "episodes.csv")
    for seed, s in lc["seeds"].items():
        mine = [r for r in rows if int(r["seed"]) == int(seed)]
        assert s["all"][0] == sum(int(r["lc_started_explore"]) for r in mine)
        assert s["all"][1] == sum(int(r["lc_started_greedy"]) for r in mine)
    q = lateral_q(out)
    assert q["episodes"] == [0, 1, 2, 3]
    assert np.asarray(q["q"]).shape == (4, 2, 4)
    assert np.isfinite(np.asarray(q["q"])).all()
