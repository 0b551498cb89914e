"""Hard safety: state-dependent action bounds from the braking criterion (docs/design.md §5).

Braking criterion between follower F and leader L with bumper gap dx (m):
    min(dx, dx + v_L^2 / 2b - v_F^2 / 2b) >= dx_SAFE.
It keeps the follower able to stop behind a leader that brakes at b as hard as it can.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from optdrive.sim.collisions import box_half_extents, half_extents
from optdrive.sim.road import Road
from optdrive.sim.state import SimState
from optdrive.sim.vehicle import nominal_steer, slip_angle, steer_gain, steer_limit, track

BIG = 1e6
REACH_STEPS = 3
"""Steps (after the bounded one) over which the ego's path is simulated while it keeps its
offset. At speed the controller takes out about 0.08 rad of heading error per step, so
three cover any lane change; `box_reach`'s analytic tail covers what is left (slower, or
turned harder). Each step costs as much as the rest of the bounds: docs/results, bench."""
SEARCH_ITERS = 5
"""Bisection steps per lateral bound (`lateral_motion_bounds`): the 2.5 m of references
that one step's steering spans (0.2 rad / k_d), halved 5 times: within 8 cm."""


def braking_ok(gap, v_follower, v_leader, b, x_safe):
    """True where the braking criterion holds (gap in m, speeds in m/s, b in m/s^2)."""
    return jnp.minimum(gap, gap + (v_leader**2 - v_follower**2) / (2.0 * b)) >= x_safe


def max_follower_speed(gap, v_leader, b, x_safe):
    """Largest follower speed (m/s) that satisfies the criterion behind a leader."""
    return jnp.sqrt(jnp.maximum(0.0, 2.0 * b * (gap - x_safe) + v_leader**2))


def min_leader_speed(gap, v_follower, b, x_safe):
    """Smallest leader speed (m/s) that satisfies the criterion in front of a follower."""
    return jnp.sqrt(jnp.maximum(0.0, v_follower**2 - 2.0 * b * (gap - x_safe)))


def gap_scale(road: Road) -> float:
    """Conservative factor from reference-line arc length to metric gap in any lane.

    A lane at offset d' from the reference line has length (1 - kappa d') per unit of s;
    the worst case over the road is 1 - max|kappa| W / 2.
    """
    return float(1.0 - abs(road.seg_kappa).max() * 0.5 * road.width)


def entering_band(road: Road, state: SimState, de, half_w, horizon):
    """(N,) bool: vehicles whose lateral motion may bring their box into the ego's band.

    The band is |d - de| < half_w (N,) (m), the lateral overlap of two boxes. A vehicle
    enters it where the lateral path it is committed to crosses the band:
    - its intention: the segment from its d to the centre of its target lane (a vehicle
      steering into the ego's lane, the way a turn signal shows it);
    - its motion: the segment from its d to d + v sin(gamma) * horizon (s), where it gets
      at its present lateral speed within the time the ego needs to brake to a stop
      (horizon = v_ego / b; e.g. one still turning back from an aborted lane change).
    This is the paper's worst case for the braking criterion (De Cooman et al. 2023: the
    leader may brake as hard as it can at any moment) applied to lateral motion: a vehicle
    may complete any lateral motion it has started or signalled, so it is treated as a
    leader or follower of the ego before the boxes overlap, not only once they do.
    """
    tgt = road.lane_center(state.target_lane)
    reach = state.d + state.v * jnp.sin(state.gamma) * horizon

    def crosses(a, b):
        return (jnp.minimum(a, b) < de + half_w) & (jnp.maximum(a, b) > de - half_w)

    return crosses(state.d, tgt) | crosses(state.d, reach)


def ego_bounds(road: Road, params, state: SimState, d_max: float, ego_vd=None, motion=None):
    """Action bounds of the ego (vehicle 0): (dv_lo, dv_hi, dd_lo, dd_hi), each () (m/s, m).

    ego_vd: optional (v, d) () (m/s, m) of the ego in place of state.v[0], state.d[0]
    (the other vehicles as in `state`). Safe moves the ego this way: under vmap over the
    ego's (v, d), only the terms that depend on the ego are then batched, not every
    per-vehicle one.
    motion: optional (dt (s), substeps) of the step the bounds are for. With it the
    lateral bounds also keep the ego's own motion inside the free interval
    (`lateral_motion_bounds`): the bounds the environment applies. Without it they bound
    where the ego's centre may go (Safe's targets at states the ego is not in).

    - dv_hi: below the speed that keeps the criterion with every visible leader that
      overlaps the ego's lateral band or is about to (`entering_band`), and with a
      stationary lane-wide obstacle at d_max (occlusion).
    - dv_lo: the ego as leader of every such visible follower.
    - dd_lo, dd_hi: the lateral interval free of non-overlapping vehicles with which the
      criterion fails (side by side included), inside the road edges, and not towards an
      overlapping vehicle with which it fails.
    Margins margin_v and margin_d shrink every bound; infeasible pairs collapse onto the
    value nearest to "keep" inside [hi, lo] (the leader has priority for speed).
    """
    b, xs = params.brake_b, params.x_safe
    se, de, ve = state.s[0], state.d[0], state.v[0]
    if ego_vd is not None:  # the arrays' entry 0 is never read below: `others` masks it
        ve, de = ego_vd
    we = state.width[0]
    ds = road.delta_s(se, state.s) * gap_scale(road)  # (N,)
    others = state.valid & (jnp.arange(state.n) != 0)
    on = params.safety_layer > 0.5  # off: physical limits and road edges only
    visible = others & (jnp.abs(ds) <= d_max) & on
    # boxes grow with their heading error (collisions.half_extents): a vehicle changing
    # lanes is wider than its width, and the ego's own heading widens its band
    lon, lat = half_extents(state)
    lon_e, lat_e = lon[0], lat[0]
    gap = jnp.abs(ds) - (lon_e + lon)
    half_w = 0.5 * we + lat + params.margin_d  # where the ego's centre may go (straight)
    overlap = jnp.abs(state.d - de) < half_w + (lat_e - 0.5 * we)
    # for the speed bounds, also those about to share the ego's band (see below)
    longitudinal = overlap | entering_band(road, state, de, half_w, ve / b)
    ahead = ds >= 0.0

    lead = visible & longitudinal & ahead
    v_hi = jnp.min(jnp.where(lead, max_follower_speed(gap, state.v, b, xs), BIG))
    occluded = max_follower_speed(d_max - 0.5 * state.length[0], 0.0, b, xs)
    v_hi = jnp.where(on, jnp.minimum(v_hi, occluded), v_hi)
    margin_v = jnp.where(on, params.margin_v, 0.0)
    dv_hi = jnp.minimum(v_hi - margin_v, params.v_max) - ve
    dv_hi = jnp.maximum(dv_hi, -ve)  # cannot brake below standstill

    foll = visible & longitudinal & ~ahead
    v_lo = jnp.max(jnp.where(foll, min_leader_speed(gap, state.v, b, xs), 0.0))
    dv_lo = jnp.where(v_lo > 0.0, v_lo + params.margin_v, 0.0) - ve
    dv_lo = jnp.maximum(dv_lo, -ve)
    dv_lo = jnp.minimum(dv_lo, dv_hi)

    crit = jnp.where(
        ahead, braking_ok(gap, ve, state.v, b, xs), braking_ok(gap, state.v, ve, b, xs)
    )
    block = visible & ~overlap & ~crit
    left = state.d > de
    d_hi = jnp.min(jnp.where(block & left, state.d - half_w, BIG))
    d_lo = jnp.max(jnp.where(block & ~left, state.d + half_w, -BIG))
    # A laterally overlapping vehicle with which the criterion fails: the ego is inside its
    # band (a tracking error took it past a lateral bound, e.g. where the curvature changes
    # within a step) or it cut in. Speed is bounded above; laterally the ego may move away
    # but not towards it, else the bounds would open the very direction it came from.
    intruded = visible & overlap & ~crit
    d_hi = jnp.minimum(
        d_hi, jnp.min(jnp.where(intruded & left, jnp.maximum(state.d - half_w, de), BIG))
    )
    d_lo = jnp.maximum(
        d_lo, jnp.max(jnp.where(intruded & ~left, jnp.minimum(state.d + half_w, de), -BIG))
    )
    d_hi = jnp.minimum(d_hi, road.width - 0.5 * we - params.margin_d)
    d_lo = jnp.maximum(d_lo, 0.5 * we + params.margin_d)
    dd_hi, dd_lo = d_hi - de, d_lo - de
    stay = jnp.clip(0.0, dd_hi, dd_lo)  # used only where dd_lo > dd_hi
    bad = dd_lo > dd_hi
    dd_lo, dd_hi = jnp.where(bad, stay, dd_lo), jnp.where(bad, stay, dd_hi)
    if motion is not None:
        m_lo, m_hi = lateral_motion_bounds(road, params, state, dd_lo, dd_hi, *motion)
        dd_lo, dd_hi = jnp.where(bad, dd_lo, m_lo), jnp.where(bad, dd_hi, m_hi)
    return dv_lo, dv_hi, dd_lo, dd_hi


def box_reach(road: Road, params, state: SimState, dd, dt: float, substeps: int):
    """Lowest and highest lateral edge () (m) of the ego's box along its path from a step
    that tracks the reference d + dd (m) until its heading error is gone.

    The path: that step, then REACH_STEPS steps keeping the offset reached (Delta-d = 0,
    the emergency option's lateral action and what sigma_pwl maps x = 0 to), at the
    present speed (the distance a heading error carries the ego sideways hardly depends
    on the speed), then the distance the heading error left after them still carries it
    at full counter-steer on the tightest curve: (1 - cos gamma) / (sin beta_max / l_r -
    kappa_max) (m).
    """
    s, d, g, v, le, we = (
        x[0] for x in (state.s, state.d, state.gamma, state.v, state.length, state.width)
    )

    def extent(kin):
        _, dk, gk, _ = kin
        lat = box_half_extents(le, we, gk)[1]
        return dk - lat, dk + lat

    kin = track(road, params, (s, d, g, v), v, d + dd, le, dt, substeps)
    lo, hi = extent(kin)

    def keep(_, carry):
        kin, lo, hi = carry
        kin = track(road, params, kin, kin[3], kin[1], le, dt, substeps)
        lo_k, hi_k = extent(kin)
        return kin, jnp.minimum(lo, lo_k), jnp.maximum(hi, hi_k)

    kin, lo, hi = jax.lax.fori_loop(0, REACH_STEPS, keep, (kin, lo, hi))
    lr = params.lr_frac * le
    k_max = float(abs(road.seg_kappa).max())
    k_max = k_max / (1.0 - k_max * 0.5 * road.width)  # in the lane farthest inside
    turn = jnp.sin(slip_angle(steer_limit(params, le), params.lr_frac)) / lr - k_max  # (rad/m)
    tail = (1.0 - jnp.cos(kin[2])) / jnp.maximum(turn, 1e-6)
    lo = jnp.minimum(lo, lo - jnp.where(kin[2] < 0.0, tail, 0.0))
    hi = jnp.maximum(hi, hi + jnp.where(kin[2] > 0.0, tail, 0.0))
    return lo, hi


def lateral_motion_bounds(road: Road, params, state: SimState, dd_lo, dd_hi, dt, substeps):
    """The lateral bounds (dd_lo, dd_hi) () (m) narrowed to the references from which the
    ego's box stays inside the free interval until it has straightened (`box_reach`).

    [dd_lo, dd_hi] bound where the ego's centre may go; its box may reach half its width
    beyond. The ego cannot stop sideways at once: steering hard towards a bound builds a
    heading error that carries it past the bound, and widens its box, before the
    controller has straightened it: off the road, or into a car beside it. This is the
    braking criterion's idea applied to lateral motion: a reference is allowed only if the
    ego can still straighten inside the interval afterwards. Keeping (0) stays allowed
    where it was (its path is the tail of the path checked one step earlier), so the
    bounds stay feasible wherever the interval does not shrink. Where no reference keeps
    the box inside, both bounds are the midpoint of the two one-sided limits.

    The box's reach grows with the reference (more steering, more heading). With one
    substep, references beyond those that saturate the steering give the same step, so
    the search runs inside that window.
    """
    de, we = state.d[0], state.width[0]
    e_lo, e_hi = de + dd_lo - 0.5 * we, de + dd_hi + 0.5 * we
    a, b = dd_lo, dd_hi
    if substeps == 1:
        nom = nominal_steer(
            road, state.s[0], de, state.gamma[0], state.v[0], state.length[0], params, dt
        )
        le = state.length[0]
        limit, gain = steer_limit(params, le), steer_gain(params, le)
        a = jnp.clip((-limit - nom) / gain, dd_lo, dd_hi)
        b = jnp.clip((limit - nom) / gain, dd_lo, dd_hi)

    lo_a, hi_a = box_reach(road, params, state, a, dt, substeps)  # box edges from each end
    lo_b, hi_b = box_reach(road, params, state, b, dt, substeps)
    # both limits as roots of functions increasing with the reference: the box's high edge
    # minus e_hi (feasible below 0), its low edge minus e_lo (feasible from 0 up). The two
    # searches run side by side as separate values, not as a stacked axis of 2: under the
    # env vmap that axis is the minor dimension, and the step ran 4 % slower with it
    # (docs/results/bench/sim_step_ab.txt, variant L).

    # each bracket keeps ends where its function was evaluated (or the given ends), so an
    # end returned as a bound is a checked one; brackets without a sign change are decided
    # at the ends, and the search runs only where one of them has one: a while loop, so
    # that under vmap it stops at once when no env in the batch needs it. That is nearly
    # every step (a bound the ego's own motion tightens is rare: 0 of 5,000 training-traffic
    # steps), and the search is a fifth of the step (docs/results, "The lateral search").
    need_h = ~(hi_b <= e_hi) & ~(hi_a > e_hi)  # the complements of the tests below
    need_l = ~(lo_a >= e_lo) & ~(lo_b < e_lo)

    def searching(c):
        return (c[0] < SEARCH_ITERS) & (need_h | need_l)

    def step(c):
        i, ha, hb, la, lb = c  # the high side's bracket, the low side's
        xh, xl = 0.5 * (ha + hb), 0.5 * (la + lb)
        right_h = box_reach(road, params, state, xh, dt, substeps)[1] - e_hi < 0.0
        right_l = box_reach(road, params, state, xl, dt, substeps)[0] - e_lo < 0.0
        return (
            i + 1,
            jnp.where(right_h, xh, ha),
            jnp.where(right_h, hb, xh),
            jnp.where(right_l, xl, la),
            jnp.where(right_l, lb, xl),
        )

    _, h_end, _, _, l_end = jax.lax.while_loop(searching, step, (0, a, b, a, b))
    # high side: the largest reference whose box stays below e_hi
    hi = jnp.where(hi_b <= e_hi, dd_hi, jnp.where(hi_a > e_hi, dd_lo, h_end))
    # low side: the smallest reference whose box stays above e_lo
    lo = jnp.where(lo_a >= e_lo, dd_lo, jnp.where(lo_b < e_lo, dd_hi, l_end))
    mid = 0.5 * (lo + hi)
    bad = lo > hi
    return jnp.where(bad, mid, lo), jnp.where(bad, mid, hi)


def _reference(lo, hi, eps):
    """The action x = 0 maps to: 0 (keep) clipped eps inside [lo, hi], or the midpoint."""
    ref = jnp.clip(0.0, lo + eps, hi - eps)
    return jnp.where(hi - lo > 2.0 * eps, ref, 0.5 * (lo + hi))


def sigma_pwl(x, lo, hi, eps=1e-2):
    """Map a normalised action x in [-1, 1] piecewise linearly onto [lo, hi].

    x = -1 -> lo, x = 1 -> hi, x = 0 -> the reference action (0 clipped eps inside).
    """
    x = jnp.clip(x, -1.0, 1.0)
    ref = _reference(lo, hi, eps)
    return jnp.where(x >= 0.0, ref + x * (hi - ref), ref + x * (ref - lo))


def sigma_pwl_inv(a, lo, hi, eps=1e-2):
    """Normalised action x in [-1, 1] that sigma_pwl maps to `a` clipped into [lo, hi]."""
    ref = _reference(lo, hi, eps)
    a = jnp.clip(a, lo, hi)
    up = jnp.where(hi - ref > 0.0, (a - ref) / jnp.maximum(hi - ref, 1e-12), 0.0)
    down = jnp.where(ref - lo > 0.0, (a - ref) / jnp.maximum(ref - lo, 1e-12), 0.0)
    return jnp.clip(jnp.where(a >= ref, up, down), -1.0, 1.0)
