"""The report's metrics on hand-made traces, against values computed by hand."""

import numpy as np
import pytest

from optdrive.experiments import metrics as M
from optdrive.options.core import LL, LR, VD, VI
from optdrive.options.core import M as MAINTAIN

LW, NL, DT = 3.5, 3, 0.1


def lane_change(duration=5.0, overshoot=0.0, pre=2.0, post=4.0):
    """d(t): lane 0 centre, a cosine move to the lane 1 centre in `duration` s, then hold;
    optionally passing the centre by `overshoot` m and coming back."""
    t = np.arange(0.0, pre + duration + post, DT)
    u = np.clip((t - pre) / duration, 0, 1)
    d = 0.5 * LW + LW * 0.5 * (1 - np.cos(np.pi * u))
    bump = (t > pre + duration) & (t < pre + duration + 2.0)
    d = d + overshoot * np.where(bump, np.sin(np.pi * (t - pre - duration) / 2.0), 0.0)
    return d


def test_lane_change_time_of_a_5s_manoeuvre():
    d = lane_change(5.0)
    (lc,) = M.lane_changes(d, np.ones_like(d, bool), DT, LW, NL)
    # the cosine profile is slower than LC_SPEED only in its first and last ~0.15 s
    assert 4.5 <= lc["time"] <= 5.0
    assert lc["overshoot"] == pytest.approx(0.0, abs=1e-9)
    assert lc["direction"] == 1.0


def test_lane_change_overshoot_and_direction():
    d = 2 * LW - lane_change(3.0, overshoot=0.3)  # mirrored: lane 1 to lane 0, a move right
    (lc,) = M.lane_changes(d, np.ones_like(d, bool), DT, LW, NL)
    assert lc["direction"] == -1.0
    assert lc["overshoot"] == pytest.approx(0.3, abs=0.01)
    d = lane_change(3.0, overshoot=0.3)
    (lc,) = M.lane_changes(d, np.ones_like(d, bool), DT, LW, NL)
    assert lc["overshoot"] == pytest.approx(0.3, abs=0.01)


def test_no_lane_change_and_dead_steps_ignored():
    d = np.full(50, 0.5 * LW)
    assert M.lane_changes(d, np.ones(50, bool), DT, LW, NL) == []
    d = lane_change(5.0)
    alive = np.zeros_like(d, bool)
    alive[:10] = True  # the episode ended before the manoeuvre
    assert M.lane_changes(d, alive, DT, LW, NL) == []


def test_episode_metrics_by_hand():
    tr = {
        "reward": np.array([[1.0, 0.5, 0.0, 9.0]]),
        "v": np.array([[10.0, 20.0, 30.0, 99.0]]),
        "d": np.array([[1.75, 1.75 + 0.5, 5.25, 0.0]]),
        "gap": np.array([[20.0, 150.0, 40.0, 1.0]]),
        "alive": np.array([[True, True, True, False]]),
        "collision": np.array([[False, False, True, False]]),
    }
    m = M.episode_metrics(tr, LW, NL, d_max=150.0)
    assert m["return"][0] == pytest.approx(1.5)
    assert m["reward_mean"][0] == pytest.approx(0.5)
    assert m["speed_mean"][0] == pytest.approx(20.0)
    assert m["following_distance"][0] == pytest.approx(30.0)  # steps with a leader only
    assert m["right_lane_share"][0] == pytest.approx(2 / 3)
    assert m["centre_offset"][0] == pytest.approx(0.5 / 3)
    assert m["collisions"][0] == 1


def test_option_activity_and_speed_change_share():
    lon = np.array([VD, VI, MAINTAIN, MAINTAIN, VD])
    lat = np.array([LL, LL, LR, MAINTAIN, LL])
    alive = np.array([True, True, True, True, False])
    tr = {"lon": lon, "lat": lat, "alive": alive}
    act = M.option_activity(tr)
    assert act["lane_left"] == pytest.approx(0.5)
    assert act["maintain"] == pytest.approx(0.5)
    assert act["vel_down"] == pytest.approx(0.25)
    assert act["emergency"] == 0.0
    # 3 counted steps with a lane change option; 2 of them change speed too
    assert M.speed_change_during_lane_change(tr) == pytest.approx(2 / 3)
    none = {"lon": -np.ones(3, int), "lat": -np.ones(3, int), "alive": np.ones(3, bool)}
    assert M.option_activity(none) == {}
    assert np.isnan(M.speed_change_during_lane_change(none))


def test_ema_and_summary():
    x = np.array([0.0, 1.0, 1.0])
    np.testing.assert_allclose(M.ema(x, 0.5), [0.0, 0.5, 0.75])
    s = M.summary([1.0, np.nan, 3.0])
    assert (s["mean"], s["min"], s["max"], s["n"]) == (2.0, 1.0, 3.0, 2)
    assert np.isnan(M.summary([])["mean"])


def test_two_lanes_in_one_move_is_one_manoeuvre_without_overshoot():
    t = np.arange(0.0, 16.0, DT)
    u = np.clip((t - 2.0) / 10.0, 0, 1)
    d = 0.5 * LW + 2 * LW * 0.5 * (1 - np.cos(np.pi * u))  # lane 0 to lane 2 in 10 s
    (lc,) = M.lane_changes(d, np.ones_like(d, bool), DT, LW, NL)
    assert 9.0 <= lc["time"] <= 10.0 and lc["overshoot"] == pytest.approx(0.0, abs=1e-9)


def test_a_following_manoeuvre_is_not_an_overshoot():
    first = lane_change(5.0, pre=2.0, post=1.0)  # lane 0 -> 1, then at once 1 -> 2
    second = first[-1] + (lane_change(5.0, pre=0.5, post=3.0) - 0.5 * LW)
    d = np.concatenate([first, second])
    lcs = M.lane_changes(d, np.ones_like(d, bool), DT, LW, NL)
    assert len(lcs) == 2
    # without the cut at the next manoeuvre, the first would overshoot by a lane width
    assert [x["overshoot"] for x in lcs] == pytest.approx([0.0, 0.0], abs=0.01)
