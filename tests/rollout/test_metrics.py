"""The one metrics set on hand-made trajectories, against values computed by hand."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from optdrive.options.core import LL, LR, VD, VI
from optdrive.options.core import M as MAINTAIN
from optdrive.rollout import Trajectory
from optdrive.rollout import metrics as M
from optdrive.sim import SimConfig
from optdrive.sim.road import make_road

ROAD = make_road(SimConfig(road="straight"))
LW, DT = ROAD.lane_width, 0.1


def traj(d, **kw) -> Trajectory:
    """A Trajectory (leaves shaped like d) with the ego at 20 m/s, alive, no leader."""
    d = np.asarray(d, np.float64)
    shape = d.shape
    first = np.zeros(shape, bool)
    first[..., 0] = True
    base = {
        "reward": np.zeros(shape),
        "alive": np.ones(shape, bool),
        "first": first,
        "collision": np.zeros(shape, bool),
        "terminated": np.zeros(shape, bool),
        "truncated": np.zeros(shape, bool),
        "v": np.full(shape, 20.0),
        "d": d,
        "gap": np.full(shape, 150.0),
        "right_open": np.ones(shape, bool),
        "lon": -np.ones(shape, int),
        "lat": -np.ones(shape, int),
        "reasons": np.zeros(shape + (2,), int),
        "overridden": np.zeros(shape, bool),
        "violation": np.zeros(shape, bool),
        "other_collisions": np.zeros(shape, int),
    }
    return Trajectory(**{**base, **kw})


def move(duration, pre=2.0, post=4.0, overshoot=0.0, start=0.5 * LW, width=LW):
    """d(t): at `start`, a cosine move by `width` in `duration` s, then hold; optionally
    passing the new centre by `overshoot` m and coming back within 2 s."""
    t = np.arange(0.0, pre + duration + post, DT)
    u = np.clip((t - pre) / duration, 0, 1)
    d = start + width * 0.5 * (1 - np.cos(np.pi * u))
    bump = (t > pre + duration) & (t < pre + duration + 2.0)
    return d + np.sign(width) * overshoot * np.where(
        bump, np.sin(np.pi * (t - pre - duration) / 2), 0
    )


def test_lane_change_time_runs_from_the_last_centred_step_to_the_first_centred_one():
    (lc,) = M.lane_change_events(traj(move(5.0)), ROAD, DT)
    # the cosine stays within CENTRED = 5 cm of either centre for ~0.4 s at each end
    assert 4.0 <= lc["time"] <= 5.0
    assert lc["overshoot"] == pytest.approx(0.0, abs=1e-6) and lc["direction"] == 1.0


def test_a_stalled_lane_change_is_one_manoeuvre_with_the_stall_in_its_time():
    """Half way across, the ego holds its offset for 3 s (a lane change cut by an unsafe
    termination, then taken up again): one change of ~8 s, not two short ones."""
    a = move(2.5, post=0.0, width=0.5 * LW)
    hold = np.full(30, a[-1])
    b = move(2.5, pre=0.0, post=4.0, start=a[-1], width=0.5 * LW)
    d = np.concatenate([a, hold, b])
    events = M.lane_change_events(traj(d), ROAD, DT)
    assert len(events) == 1
    assert 7.0 <= events[0]["time"] <= 8.1
    steps = M.lane_change_steps(d, np.ones_like(d, bool), traj(d).first, ROAD, DT)
    assert int(np.sum(steps["started"])) == 1 and int(np.sum(steps["completed"])) == 1


def test_a_wait_a_few_cm_off_the_centre_before_a_change_is_not_part_of_it():
    """The ego drifts 8 cm off its centre (outside CENTRED, inside the band) and holds
    there for 10 s before it starts a 5 s change: the change takes ~5 s, not 15 s."""
    drift = move(0.5, post=0.0, width=0.08)
    hold = np.full(100, drift[-1])
    change = move(5.0, pre=0.0, start=drift[-1], width=LW - 0.08)
    (lc,) = M.lane_change_events(traj(np.concatenate([drift, hold, change])), ROAD, DT)
    assert 4.0 <= lc["time"] <= 5.1


def test_a_change_that_stalls_near_its_new_centre_counts_to_the_end():
    """Held still 10 cm short of the new centre for 3 s (inside the new lane's band, not
    centred): the hold is part of the change, which completes when centred."""
    a = move(4.0, post=0.0, width=LW - 0.1)
    hold = np.full(30, a[-1])
    b = move(1.0, pre=0.0, start=a[-1], width=0.1)
    (lc,) = M.lane_change_events(traj(np.concatenate([a, hold, b])), ROAD, DT)
    assert 7.0 <= lc["time"] <= 8.1


def test_a_change_with_an_unsafe_lateral_termination_on_the_way_is_marked_cut():
    a = move(2.5, post=0.0, width=0.5 * LW)
    d = np.concatenate(
        [
            a,
            np.full(30, a[-1]),
            move(2.5, pre=0.0, start=a[-1], width=0.5 * LW),
            move(5.0, start=1.5 * LW),
        ]
    )
    reasons = np.zeros(d.shape + (2,), int)
    reasons[len(a), 1] = M.UNSAFE  # the first change's option is broken off half way
    reasons[len(a) + 5, 0] = M.UNSAFE  # a longitudinal one does not cut a lane change
    events = M.lane_change_events(traj(d, reasons=reasons), ROAD, DT)
    assert [e["cut"] for e in events] == [True, False]
    assert M.lane_change_stats(traj(d, reasons=reasons), ROAD, DT)["cut"] == [True, False]


def test_an_abandoned_lane_change_starts_but_does_not_complete():
    out = move(2.0, post=0.0, width=1.0)
    back = move(2.0, pre=0.0, post=2.0, start=out[-1], width=-1.0)
    d = np.concatenate([out, back])
    steps = M.lane_change_steps(d, np.ones_like(d, bool), traj(d).first, ROAD, DT)
    assert int(np.sum(steps["started"])) == 1 and int(np.sum(steps["completed"])) == 0
    assert M.lane_change_events(traj(d), ROAD, DT) == []


def test_overshoot_and_direction():
    d = 1.5 * LW - (move(3.0, overshoot=0.3) - 0.5 * LW)  # lane 1 to lane 0: a move right
    (lc,) = M.lane_change_events(traj(d), ROAD, DT)
    assert lc["direction"] == -1.0 and lc["overshoot"] == pytest.approx(0.3, abs=0.01)
    (lc,) = M.lane_change_events(traj(move(3.0, overshoot=0.3)), ROAD, DT)
    assert lc["direction"] == 1.0 and lc["overshoot"] == pytest.approx(0.3, abs=0.01)


def test_an_excursion_after_the_change_has_settled_is_not_its_overshoot():
    """Arrived, centred for 2 s, then a next change begun and given up (0.5 m out and
    back): that excursion is a manoeuvre of its own, not the first one's overshoot."""
    arrive = move(3.0, post=2.0)
    out = move(1.0, pre=0.0, post=0.0, start=arrive[-1], width=0.5)
    back = move(1.0, pre=0.0, post=2.0, start=out[-1], width=-0.5)
    (lc,) = M.lane_change_events(traj(np.concatenate([arrive, out, back])), ROAD, DT)
    assert lc["overshoot"] == pytest.approx(0.0, abs=M.CENTRED)


def test_a_next_lane_change_option_given_up_at_once_is_not_an_overshoot():
    """Arrived, and at once (inside SETTLED) the master picks lane_left again, then
    lane_right back after 1 s: 0.5 m out is that option's, not the first change's. The same
    excursion with no option chosen (continuous, IDM/MOBIL) is an overshoot."""
    arrive = move(3.0, post=0.3)
    out = move(1.0, pre=0.0, post=0.0, start=arrive[-1], width=0.5)
    back = move(1.0, pre=0.0, post=2.0, start=out[-1], width=-0.5)
    d = np.concatenate([arrive, out, back])
    (plain,) = M.lane_change_events(traj(d), ROAD, DT)
    assert plain["overshoot"] == pytest.approx(0.5, abs=0.02)
    n_arrive, n_out = len(arrive), len(out)
    lat = np.full(d.shape, MAINTAIN)
    lat[20:n_arrive] = LL  # the change (pre = 2 s of maintain before it)
    lat[n_arrive : n_arrive + n_out] = LL  # the next one, given up...
    lat[n_arrive + n_out : n_arrive + n_out + 10] = LR  # ...back to this lane's centre
    reasons = np.zeros(d.shape + (2,), int)
    reached = M.REASON_NAMES.index("target_reached")
    reasons[[n_arrive - 1, n_arrive + n_out - 1, n_arrive + n_out + 9], 1] = reached
    (lc,) = M.lane_change_events(traj(d, lat=lat, lon=lat, reasons=reasons), ROAD, DT)
    assert lc["overshoot"] == pytest.approx(0.0, abs=M.CENTRED)
    assert lc["time"] == plain["time"]


def test_a_following_manoeuvre_is_not_an_overshoot():
    first = move(5.0, pre=2.0, post=1.0)  # lane 0 -> 1, then at once 1 -> 2
    second = move(5.0, pre=0.5, post=3.0, start=first[-1])
    lcs = M.lane_change_events(traj(np.concatenate([first, second])), ROAD, DT)
    assert len(lcs) == 2
    # (up to CENTRED: the next change starts where the ego leaves the centre band)
    assert [x["overshoot"] for x in lcs] == pytest.approx([0.0, 0.0], abs=M.CENTRED)


def test_dead_steps_and_episode_starts_stop_the_tracking():
    d = move(5.0)
    alive = np.zeros_like(d, bool)
    alive[:10] = True  # the episode ended before the manoeuvre
    assert M.lane_change_events(traj(d, alive=alive), ROAD, DT) == []
    # a reset puts the ego back in lane 0 after a change into lane 1: no change back
    d2 = np.concatenate([move(3.0), np.full(20, 0.5 * LW)])
    first = np.zeros_like(d2, bool)
    first[[0, len(d2) - 20]] = True
    assert len(M.lane_change_events(traj(d2, first=first), ROAD, DT)) == 1
    assert len(M.lane_change_events(traj(d2), ROAD, DT)) == 2  # without the reset: two


def test_episode_metrics_by_hand_in_and_out_of_jit():
    tr = traj(
        np.array([[0.5 * LW, 0.5 * LW + 0.5, 1.5 * LW, 0.0]]),
        reward=np.array([[1.0, 0.5, 0.0, 9.0]]),
        v=np.array([[10.0, 20.0, 30.0, 99.0]]),
        gap=np.array([[20.0, 150.0, 40.0, 1.0]]),
        alive=np.array([[True, True, True, False]]),
        collision=np.array([[False, False, True, False]]),
        violation=np.array([[False, True, False, True]]),
        other_collisions=np.array([[0, 2, 0, 5]]),
    )
    m = M.episode_metrics(tr, ROAD, DT, d_max=150.0)
    assert m["steps"][0] == 3 and m["collisions"][0] == 1
    assert m["return"][0] == pytest.approx(1.5) and m["reward_mean"][0] == pytest.approx(0.5)
    assert m["speed_mean"][0] == pytest.approx(20.0)
    assert m["distance"][0] == pytest.approx(6.0)
    assert m["following_distance"][0] == pytest.approx(30.0)  # steps with a leader only
    assert m["right_lane_share"][0] == pytest.approx(2 / 3)
    assert m["centre_offset"][0] == pytest.approx(0.5 / 3)
    assert m["bound_violations"][0] == 1 and m["other_collisions"][0] == 2
    jitted = jax.jit(lambda t: M.episode_metrics(t, ROAD, DT, 150.0))(
        jax.tree_util.tree_map(jnp.asarray, tr)
    )
    for k in M.EPISODE_METRICS:
        np.testing.assert_allclose(np.asarray(jitted[k]), np.asarray(m[k]), rtol=1e-6)
    assert set(m) == set(M.EPISODE_METRICS)


def test_option_activity_and_speed_change_share():
    lon = np.array([VD, VI, MAINTAIN, MAINTAIN, VD])
    lat = np.array([LL, LL, LR, MAINTAIN, LL])
    alive = np.array([True, True, True, True, False])
    tr = traj(np.full(5, 0.5 * LW), lon=lon, lat=lat, alive=alive)
    act = M.option_activity(tr)
    assert act["lane_left"] == pytest.approx(0.5)
    assert act["maintain"] == pytest.approx(0.5)
    assert act["vel_down"] == pytest.approx(0.25)
    assert act["emergency"] == 0.0
    # 3 counted steps with a lane change option; 2 of them change speed too
    assert M.speed_change_during_lane_change(tr) == pytest.approx(2 / 3)
    none = traj(np.full(3, 0.5 * LW))
    assert M.option_activity(none) == {}
    assert np.isnan(M.speed_change_during_lane_change(none))


def test_ema_and_summary():
    x = np.array([0.0, 1.0, 1.0])
    np.testing.assert_allclose(M.ema(x, 0.5), [0.0, 0.5, 0.75])
    s = M.summary([1.0, np.nan, 3.0])
    assert (s["mean"], s["min"], s["max"], s["n"]) == (2.0, 1.0, 3.0, 2)
    assert np.isnan(M.summary([])["mean"])


def test_trajectory_round_trips_through_stored_traces_and_names_a_missing_one():
    tr = traj(move(3.0))
    back = Trajectory.from_traces(tr.traces())
    np.testing.assert_array_equal(back.d, tr.d)
    stored = tr.traces()
    del stored["violation"]
    with pytest.raises(ValueError, match="violation"):
        Trajectory.from_traces(stored)


def test_reward_costs_by_hand_with_a_collision():
    from optdrive.sim import EnvParams

    params = EnvParams()  # weights 0.8 / 1.25 / 0.15 / 0.35, limit 30 m/s, headway 2 s
    W = 0.8 + 1.25 + 0.15 + 0.35
    tr = traj(
        np.array([[0.5 * LW, 0.5 * LW + 0.9, 1.5 * LW, 0.5 * LW]]),
        v=np.array([[30.0, 15.0, 30.0, 30.0]]),
        gap=np.array([[30.0, 150.0, 150.0, 5.0]]),  # headway 1 s at step 0
        collision=np.array([[False, False, False, True]]),
    )
    c = {k: float(v[0]) for k, v in M.reward_costs(tr, ROAD, params).items()}
    assert c["cost_following"] == pytest.approx(0.8 * 0.5 / W / 4)  # the colliding step: none
    assert c["cost_speed"] == pytest.approx(1.25 * 0.5 / W / 4)
    assert c["cost_centre"] == pytest.approx(0.15 * (0.9 / (0.5 * LW)) / W / 4)
    span = ROAD.width - LW
    p_r = ((0.5 * LW + 0.9 - 0.5 * LW) / span, (1.5 * LW - 0.5 * LW) / span)
    assert c["cost_right"] == pytest.approx(0.35 * sum(p_r) / W / 4)
    assert c["cost_collision"] == pytest.approx(2.0 / 4)  # its reward is -1, not 1
