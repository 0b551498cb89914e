"""IDM and MOBIL behaviour in the simulator."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import optdrive
from optdrive.sim import EnvParams, SimConfig
from optdrive.sim.neighbours import lane_neighbours
from optdrive.sim.traffic import traffic_actions

from .helpers import build

P = EnvParams()


def _run(env, state, steps):
    state = env.with_bounds(state, P)

    def body(st, _):
        _, st, *_ = env.step_env(jax.random.PRNGKey(0), st, jnp.zeros(2), P)
        return st, st

    _, traj = jax.jit(lambda st: jax.lax.scan(body, st, None, length=steps))(state)
    return jax.tree_util.tree_map(np.asarray, traj)


def test_idm_free_road_tends_to_desired_speed():
    env = optdrive.make(
        config=SimConfig(road="straight", n_lanes=1, n_vehicles=2, scenario="overtaking")
    )
    # the ego cruises 500 m ahead at 25 m/s so the ring road stays free for vehicle 1
    state = build(env.road, [{"s": 1500.0, "v": 25.0}, {"s": 1000.0, "v": 15.0, "v_des": 25.0}])
    traj = _run(env, state, 600)
    v = traj.v[:, 1]
    assert abs(v[-1] - 25.0) < 0.3
    assert np.all(np.diff(v) >= -1e-4) and v.max() <= 25.0 + 1e-3


@pytest.mark.slow  # a long rollout of its own scenario
def test_idm_stops_behind_standstill_obstacle_at_s0_or_more():
    env = optdrive.make(
        config=SimConfig(road="straight", n_lanes=1, n_vehicles=3, scenario="overtaking")
    )
    vehicles = [
        {"s": 0.0, "v": 0.0},
        {"s": 900.0, "v": 25.0, "v_des": 30.0},
        {"s": 1000.0, "v": 0.0, "v_des": 0.0},
    ]
    traj = _run(env, build(env.road, vehicles), 900)
    gap = traj.s[:, 2] - traj.s[:, 1] - 0.5 * (traj.length[:, 1] + traj.length[:, 2])
    assert gap.min() >= P.idm_s0 - 1e-3
    # IDM creeps towards s0 asymptotically: nearly stopped, close to s0, never below it
    assert traj.v[-1, 1] < 0.2 and gap[-1] < P.idm_s0 + 1.0
    assert abs(traj.s[-1, 2] - 1000.0) < 1e-3  # the obstacle did not move


ENV3 = optdrive.make(config=SimConfig(road="straight", n_vehicles=4, scenario="overtaking"))


@jax.jit
def _target_lanes(state, params):
    # one compiled program (params traced), not a few hundred op-by-op compiles
    _, _, tgt = traffic_actions(ENV3.road, params, state, lane_neighbours(ENV3.road, state))
    return tgt


def _targets(vehicles, params=P):
    return np.asarray(_target_lanes(build(ENV3.road, vehicles, n=4), params))


EGO_FAR = {"s": 1500.0, "lane": 2, "v": 25.0}
LAX_CRITERION = {"brake_b": 1e4, "x_safe": 0.5}
"""A braking criterion that passes any positive gap (to test MOBIL's own checks alone)."""
SLOW = {"s": 530.0, "lane": 0, "v": 15.0, "v_des": 15.0}


def test_mobil_changes_lane_when_it_gains():
    me = {"s": 500.0, "lane": 0, "v": 25.0, "v_des": 30.0}
    assert _targets([EGO_FAR, me, SLOW])[1] == 1


def test_mobil_refuses_when_new_follower_would_brake_harder_than_b_safe():
    me = {"s": 500.0, "lane": 0, "v": 25.0, "v_des": 30.0}
    fast = {"s": 480.0, "lane": 1, "v": 35.0, "v_des": 35.0}
    assert _targets([EGO_FAR, me, SLOW, fast])[1] == 0
    # an impolite driver (p = 0) still refuses; with a lax b_safe (and a lax braking
    # criterion, which refuses this gap too) it changes: b_safe decides
    selfish = P.replace(mobil_p=0.0)
    assert _targets([EGO_FAR, me, SLOW, fast], selfish)[1] == 0
    assert _targets([EGO_FAR, me, SLOW, fast], selfish.replace(**LAX_CRITERION))[1] == 0
    lax = selfish.replace(mobil_b_safe=1e4, **LAX_CRITERION)
    assert _targets([EGO_FAR, me, SLOW, fast], lax)[1] == 1


def test_mobil_keeps_right_on_a_free_road():
    me = {"s": 500.0, "lane": 1, "v": 30.0, "v_des": 30.0}
    assert _targets([EGO_FAR, me])[1] == 0


def test_mobil_refuses_to_merge_behind_a_straddling_vehicle_it_cannot_follow():
    """Found by the random-ego rollouts: a vehicle drifting over the lane marking is the
    leader in both lanes, so keep-right alone pushed the follower into its lane 2 m behind."""
    me = {"s": 500.0, "lane": 1, "v": 27.0, "v_des": 30.0}
    straddler = {"s": 507.0, "d": 3.7, "v": 17.0, "target_lane": 0}
    beside = {"s": 500.0, "lane": 2, "v": 27.0}  # the ego, blocking the escape to the left
    assert _targets([beside, me, straddler])[1] == 1
    # the own-braking check stops it (as does the braking criterion): lax in both, it
    # merges right
    assert _targets([beside, me, straddler], P.replace(**LAX_CRITERION))[1] == 1
    assert _targets([beside, me, straddler], P.replace(mobil_b_safe=1e4))[1] == 1
    assert _targets([beside, me, straddler], P.replace(mobil_b_safe=1e4, **LAX_CRITERION))[1] == 0


def test_simultaneous_merges_into_one_lane_give_way_to_the_left_move():
    """Two vehicles side by side in lanes 0 and 2 both want lane 1: only the left move runs."""
    slow = {"s": 540.0, "lane": 0, "v": 15.0, "v_des": 15.0}
    low = {"s": 500.0, "lane": 0, "v": 25.0, "v_des": 30.0}  # overtakes: wants lane 1
    high = {"s": 501.0, "lane": 2, "v": 25.0, "v_des": 25.0}  # keeps right: wants lane 1
    far = {"s": 1500.0, "lane": 2, "v": 25.0}
    tgt = _targets([far, low, high, slow])
    assert tgt[1] == 1 and tgt[2] == 2
    # without the vehicle in lane 0 the move to the right goes ahead
    assert _targets([far, {**low, "s": 1000.0}, high, {**slow, "s": 1100.0}])[2] == 1


def test_lane_change_aborts_when_target_lane_fills_alongside():
    me = {"s": 500.0, "d": 2.6, "v": 25.0, "target_lane": 1}  # centre still in lane 0
    other = {"s": 501.0, "lane": 1, "v": 25.0}
    far = {"s": 1500.0, "lane": 2, "v": 25.0}
    assert _targets([far, me, other])[1] == 0
    assert _targets([far, me, {**other, "s": 1000.0}])[1] == 1


def test_lane_change_turns_back_when_the_braking_criterion_with_the_target_lane_fails():
    """Issue 16: a slow car half-way into the next lane (centre not yet across) goes on only
    while the braking criterion holds with that lane's follower: a car 25 m behind at
    18 m/s against its 6 m/s fails it (25 + (36 - 324) / 10 < 5), so it steers back; the
    same follower at 9 m/s passes it. No vehicle alongside: the old rule saw nothing."""
    me = {"s": 500.0, "d": 2.6, "v": 6.0, "v_des": 6.0, "target_lane": 1}
    behind = {"s": 475.0, "lane": 1, "v": 18.0}
    far = {"s": 1500.0, "lane": 2, "v": 25.0}
    assert _targets([far, me, behind])[1] == 0
    assert _targets([far, me, {**behind, "v": 9.0}])[1] == 1
    # once its centre is across, it completes the change (the follower brakes for it)
    assert _targets([far, {**me, "d": 3.7}, behind])[1] == 1


def test_no_lane_change_starts_while_the_braking_criterion_with_the_target_lane_fails():
    """MOBIL's own check is IDM's braking; at jam speeds IDM accepts gaps below x_safe.
    Behind a stopped car at 2 m/s, MOBIL wants the next lane with its leader 4.0 m ahead
    (IDM brakes 1.7 m/s^2 there), which the braking criterion refuses (4.0 < x_safe = 5);
    at 5.5 m it starts."""
    me = {"s": 500.0, "lane": 0, "v": 2.0, "v_des": 30.0}
    stopped = {"s": 507.0, "lane": 0, "v": 0.0, "v_des": 0.0}
    left = {"s": 508.5, "lane": 1, "v": 2.0, "v_des": 2.0}
    far = {"s": 1500.0, "lane": 2, "v": 25.0}
    assert _targets([far, me, stopped, left])[1] == 0
    assert _targets([far, me, stopped, {**left, "s": 510.0}])[1] == 1
    # MOBIL alone (the criterion made lax) would start the change at 4.0 m
    lax = P.replace(x_safe=3.0)
    assert _targets([far, me, stopped, left], lax)[1] == 1


@pytest.mark.slow  # a long rollout of its own scenario
def test_overtaking_benchmark_vehicle_keeps_its_lane_and_the_idm_ego_passes_it():
    """Regression: an IDM/MOBIL slow vehicle yielded to the approaching ego by moving left."""
    from optdrive.sim.idm_ego import idm_ego_action

    env = optdrive.make(config=SimConfig(road="straight", n_vehicles=4, scenario="overtaking"))
    _, state = env.reset(jax.random.PRNGKey(0), P)

    def body(st, _):
        a = idm_ego_action(env, st, P)
        _, st, *_ = env.step_env(jax.random.PRNGKey(0), st, a, P)
        return st, st

    _, traj = jax.jit(lambda st: jax.lax.scan(body, st, None, length=400))(state)
    d, s = np.asarray(traj.d), np.asarray(traj.s)
    centre = float(env.road.lane_center(0))
    assert np.abs(d[:, 1] - centre).max() < 1e-3  # the slow vehicle never leaves lane 0
    assert d[:, 0].max() > centre + 0.5 * env.road.lane_width  # the ego went round it
    assert s[-1, 0] > s[-1, 1] and not np.asarray(traj.ego_collided).any()


@pytest.mark.parametrize("n", [1, 5, 50])
def test_settling_the_lane_decision_in_a_loop_equals_the_elementwise_rule(n):
    """traffic._settle_once (a loop over two halves of the vehicles, for XLA's sake) keeps
    the target lane where the change is clear and falls back to the centre lane where not,
    for any vehicle count (odd ones split unevenly), under jit and vmap."""
    from optdrive.sim.traffic import _settle_once

    k1, k2, k3 = jax.random.split(jax.random.PRNGKey(n), 3)
    centre = jax.random.randint(k1, (4, n), 0, 3)
    tgt = jax.random.randint(k2, (4, n), 0, 3)
    ok = jax.random.bernoulli(k3, 0.5, (4, n))
    got = jax.jit(jax.vmap(_settle_once))(centre, tgt, ok)
    want = np.where((np.asarray(centre) != np.asarray(tgt)) & ~np.asarray(ok), centre, tgt)
    np.testing.assert_array_equal(got, want)
    assert got.shape == (4, n) and got.dtype == jnp.int32
    if n > 1:  # both branches of the rule occur: the comparison has teeth
        assert (np.asarray(got) != np.asarray(tgt)).any() and (
            np.asarray(got) == np.asarray(tgt)
        ).any()
