"""Traffic policies: IDM + MOBIL, and the rule-based slow/normal/fast driver.

Both are deterministic. Longitudinally both follow IDM towards their own desired speed;
laterally IDM vehicles decide with MOBIL and rule-based ones with simple rules (overtake
a slower leader when the left lane is free, return right when the right lane is free).
A lane change runs to the target lane's centre before a new decision is taken, and it is
safe for the whole manoeuvre: until the vehicle's centre is across, the braking criterion
must hold with the target lane's leader and follower (the ego included) at every step, or
the vehicle steers back (`target_lane_clear`).
Outputs are the low-level references (dv, dd) that every vehicle's controllers track.
"""

from __future__ import annotations

import jax.numpy as jnp

from optdrive.sim.fusion import map_in_chunks
from optdrive.sim.neighbours import BIG, LaneNeighbours
from optdrive.sim.road import Road
from optdrive.sim.safety import braking_ok
from optdrive.sim.state import IDM, SimState

CENTRED = 0.3
"""A vehicle within this distance (m) of its target lane's centre takes lane decisions."""
SIDE_CLEARANCE = 10.0
"""Bumper gap (m) a move to the right needs in the lane beyond its target (see below)."""


def idm_free(v, v_des, params):
    """IDM free-road term 1 - (v / v_des)^delta (...,); computed once per vehicle.

    v_des ~ 0 is a vehicle that wants to stand still (an obstacle): -1 while moving.
    """
    return jnp.where(
        v_des > 0.1,
        1.0 - (v / jnp.maximum(v_des, 0.1)) ** params.idm_delta,
        jnp.where(v > 0.0, -1.0, 0.0),
    )


def idm_accel(v, v_lead, gap, free, params):
    """IDM acceleration (m/s^2) at speed v behind a leader at bumper gap `gap` (m).

    `free` is idm_free(v, v_des) of the same vehicle. gap >= BIG / 2 means a free road;
    gaps are floored at 0.1 m to stay finite. Standing still, the result is floored at 0
    (IDM never reverses).
    """
    sqrt_ab = jnp.sqrt(params.idm_a * params.idm_b)
    s_star = params.idm_s0 + jnp.maximum(0.0, v * params.idm_T + v * (v - v_lead) / (2 * sqrt_ab))
    interaction = jnp.where(gap < 0.5 * BIG, (s_star / jnp.maximum(gap, 0.1)) ** 2, 0.0)
    a = params.idm_a * (free - interaction)
    return jnp.where(v > 0.0, a, jnp.maximum(a, 0.0))


def _take(x, idx):
    """x[idx] with idx == N (none) mapped to a harmless value; (..., ) gathers."""
    return jnp.take(x, jnp.minimum(idx, x.shape[0] - 1))


def mobil_incentives(road: Road, params, state: SimState, nb: LaneNeighbours):
    """MOBIL for every vehicle: (gain_left, gain_right, safe_left, safe_right), each (N,).

    gain = own advantage + p (new follower's + old follower's advantage) - threshold,
    threshold = a_th +- keep-right bias; safe requires the new follower and the vehicle
    itself to brake at most b_safe, and gaps above s0 in the target lane. Evaluated from
    the vehicle's target lane (where a centred vehicle drives).
    """
    n_lanes = road.n_lanes
    rows = jnp.arange(state.n)
    lane = jnp.clip(state.target_lane, 0, n_lanes - 1)
    v = state.v

    def lane_cols(arr, lane_idx):
        return arr[rows, jnp.clip(lane_idx, 0, n_lanes - 1)]

    lead_i, lead_g = lane_cols(nb.lead_idx, lane), lane_cols(nb.lead_gap, lane)
    foll_i, foll_g = lane_cols(nb.foll_idx, lane), lane_cols(nb.foll_gap, lane)
    free = idm_free(v, state.v_des, params)
    v_lead = jnp.where(lead_g < 0.5 * BIG, _take(v, lead_i), v)
    a_now = idm_accel(v, v_lead, lead_g, free, params)
    # old follower: now behind me, after the change behind my current leader
    has_f = foll_g < 0.5 * BIG
    v_f, free_f = _take(v, foll_i), _take(free, foll_i)
    a_f = idm_accel(v_f, v, foll_g, free_f, params)
    gap_f_new = jnp.where(lead_g < 0.5 * BIG, foll_g + state.length + lead_g, BIG)
    a_f_new = idm_accel(v_f, v_lead, gap_f_new, free_f, params)
    old_gain = jnp.where(has_f, a_f_new - a_f, 0.0)

    def side(offset):
        tgt = lane + offset
        exists = (tgt >= 0) & (tgt < n_lanes)
        li, lg = lane_cols(nb.lead_idx, tgt), lane_cols(nb.lead_gap, tgt)
        fi, fg = lane_cols(nb.foll_idx, tgt), lane_cols(nb.foll_gap, tgt)
        vl = jnp.where(lg < 0.5 * BIG, _take(v, li), v)
        a_me = idm_accel(v, vl, lg, free, params)
        has_nf = fg < 0.5 * BIG
        vnf, free_nf = _take(v, fi), _take(free, fi)
        gap_nf_before = jnp.where(lg < 0.5 * BIG, fg + state.length + lg, BIG)
        a_nf = idm_accel(vnf, vl, gap_nf_before, free_nf, params)
        a_nf_new = idm_accel(vnf, v, fg, free_nf, params)
        new_gain = jnp.where(has_nf, a_nf_new - a_nf, 0.0)
        # beyond MOBIL's new-follower check, the changer itself must not have to brake
        # harder than b_safe behind its new leader (it may merge right behind a vehicle
        # that occupies both lanes, e.g. one drifting over the lane marking)
        safe = (
            exists
            & (lg > params.idm_s0)
            & (fg > params.idm_s0)
            & (~has_nf | (a_nf_new >= -params.mobil_b_safe))
            & (a_me >= -params.mobil_b_safe)
        )
        gain = a_me - a_now + params.mobil_p * (new_gain + old_gain)
        return gain, safe

    gain_l, safe_l = side(+1)
    gain_r, safe_r = side(-1)
    gain_l = gain_l - (params.mobil_a_th + params.mobil_bias)
    gain_r = gain_r - (params.mobil_a_th - params.mobil_bias)
    return gain_l, gain_r, safe_l, safe_r


def rule_decisions(road: Road, params, state: SimState, nb: LaneNeighbours):
    """Rule-based lateral wishes: (go_left, go_right), each (N,) bool.

    Left: a leader closer than rule_headway (s) drives slower than my desired speed - 1 m/s,
    and the left lane is free (braking criterion with its leader and follower, and a longer
    gap ahead there). Right: the right lane is free and its leader is no obstacle.
    """
    n_lanes = road.n_lanes
    rows = jnp.arange(state.n)
    lane = jnp.clip(state.target_lane, 0, n_lanes - 1)
    v = state.v
    b, xs = params.brake_b, params.x_safe

    def col(arr, tgt):
        return arr[rows, jnp.clip(tgt, 0, n_lanes - 1)]

    lg0 = col(nb.lead_gap, lane)
    vl0 = jnp.where(lg0 < 0.5 * BIG, _take(v, col(nb.lead_idx, lane)), BIG)
    blocked = (lg0 < params.rule_headway * v) & (vl0 < state.v_des - 1.0)

    def free(tgt, need_ahead):
        exists = (tgt >= 0) & (tgt < n_lanes)
        lg, fg = col(nb.lead_gap, tgt), col(nb.foll_gap, tgt)
        vl = jnp.where(lg < 0.5 * BIG, _take(v, col(nb.lead_idx, tgt)), BIG)
        vf = jnp.where(fg < 0.5 * BIG, _take(v, col(nb.foll_idx, tgt)), 0.0)
        ok_lead = (lg >= 0.5 * BIG) | braking_ok(lg, v, vl, b, xs)
        ok_foll = (fg >= 0.5 * BIG) | braking_ok(fg, vf, v, b, xs)
        return exists & ok_lead & ok_foll & need_ahead(lg, vl)

    go_left = blocked & free(lane + 1, lambda lg, vl: lg > lg0 + 10.0)
    clear_right = lambda lg, vl: (lg > params.rule_headway * 2.0 * v) | (vl >= state.v_des)  # noqa: E731
    go_right = ~blocked & free(lane - 1, clear_right)
    return go_left, go_right


def target_lane_clear(params, state: SimState, nb: LaneNeighbours, lane):
    """(N,) bool: the braking criterion holds with the leader and the follower in `lane` (N,).

    Neighbours are the lane's occupants (box or target lane, see neighbours.occupancy), so a
    vehicle alongside (gap < 0) or merging into that lane from its other side fails it too.
    """
    rows = jnp.arange(state.n)
    b, xs, v = params.brake_b, params.x_safe, state.v
    lg, fg = nb.lead_gap[rows, lane], nb.foll_gap[rows, lane]
    vl = _take(v, nb.lead_idx[rows, lane])
    vf = _take(v, nb.foll_idx[rows, lane])
    ok_lead = (lg >= 0.5 * BIG) | braking_ok(lg, v, vl, b, xs)
    ok_foll = (fg >= 0.5 * BIG) | braking_ok(fg, vf, v, b, xs)
    return ok_lead & ok_foll


def _settle_once(centre_lane, new_tgt, ok):
    """(N,) int32: new_tgt, or centre_lane where the change it asks for is not clear (ok).

    Run over two halves of the vehicles (sim.fusion): as plain elementwise code, XLA:CPU
    fused the whole lane decision (MOBIL, the rules, the clearance checks) into each of its
    three consumers (the IDM accelerations' gathers, dd and the new state) and computed it
    three times: 8 % of the env step.
    """

    def settle(x):
        c, t, clear = x
        return jnp.where((c != t) & ~clear, c, t)

    return map_in_chunks(settle, (centre_lane, new_tgt, ok))


def traffic_actions(road: Road, params, state: SimState, nb: LaneNeighbours):
    """References of every vehicle under its own policy: (dv, dd, target_lane), each (N,).

    The ego's entries are meaningless (the caller overrides them).
    """
    n_lanes = road.n_lanes
    rows = jnp.arange(state.n)
    centre_lane = road.lane_of(state.d)
    tgt = state.target_lane
    centred = jnp.abs(state.d - road.lane_center(tgt)) < CENTRED

    gain_l, gain_r, safe_l, safe_r = mobil_incentives(road, params, state, nb)
    idm_left = safe_l & (gain_l > 0.0) & (~safe_r | (gain_r <= 0.0) | (gain_l >= gain_r))
    idm_right = safe_r & (gain_r > 0.0) & ~idm_left
    rule_left, rule_right = rule_decisions(road, params, state, nb)
    is_idm = state.kind == IDM
    left = jnp.where(is_idm, idm_left, rule_left) & centred
    right = jnp.where(is_idm, idm_right, rule_right & ~rule_left) & centred
    # Two vehicles may decide in the same step to merge into one lane from both sides,
    # unaware of each other. Moves to the left (overtaking) have priority: a move to the
    # right needs the lane beyond its target to be clear alongside.
    beyond = jnp.clip(tgt - 2, 0, n_lanes - 1)
    clear = (tgt - 2 < 0) | (
        (nb.lead_gap[rows, beyond] > SIDE_CLEARANCE) & (nb.foll_gap[rows, beyond] > SIDE_CLEARANCE)
    )
    right = right & clear
    new_tgt = jnp.clip(tgt + left.astype(jnp.int32) - right.astype(jnp.int32), 0, n_lanes - 1)
    # A lane change is safe for the whole manoeuvre, not only when it starts: until the
    # vehicle's centre has crossed into the target lane, it keeps the braking criterion with
    # that lane's leader and follower (the ego included) at every step, and where it fails
    # it does not start, or steers back to the lane its centre is still in.
    ok = target_lane_clear(params, state, nb, new_tgt)
    new_tgt = _settle_once(centre_lane, new_tgt, ok)

    # longitudinal: IDM towards the leader in the current and (if changing) target lane
    free = idm_free(state.v, state.v_des, params)

    def lead_accel(lane_idx):
        g = nb.lead_gap[rows, lane_idx]
        vl = jnp.where(g < 0.5 * BIG, _take(state.v, nb.lead_idx[rows, lane_idx]), state.v)
        return idm_accel(state.v, vl, g, free, params)

    acc = jnp.minimum(lead_accel(centre_lane), lead_accel(new_tgt))
    dv = acc / params.k_v
    dd = road.lane_center(new_tgt) - state.d
    return dv, dd, new_tgt
