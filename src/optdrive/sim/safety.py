"""Hard safety: state-dependent action bounds from the braking criterion (docs/design.md §5).

Braking criterion between follower F and leader L with bumper gap dx (m):
    min(dx, dx + v_L^2 / 2b - v_F^2 / 2b) >= dx_SAFE.
It keeps the follower able to stop behind a leader that brakes at b as hard as it can.
"""

from __future__ import annotations

import jax.numpy as jnp

from optdrive.sim.road import Road
from optdrive.sim.state import SimState

BIG = 1e6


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


def ego_bounds(road: Road, params, state: SimState, d_max: float, ego_vd=None):
    """Action bounds of the ego (vehicle 0): (dv_lo, dv_hi, dd_lo, dd_hi), each () (m/s, m).

    ego_vd: optional (v, d) () (m/s, m) of the ego in place of state.v[0], state.d[0]
    (the other vehicles as in `state`). Safe moves the ego this way: under vmap over the
    ego's (v, d), only the terms that depend on the ego are then batched, not every
    per-vehicle one.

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
    le, we = state.length[0], state.width[0]
    ds = road.delta_s(se, state.s) * gap_scale(road)  # (N,)
    others = state.valid & (jnp.arange(state.n) != 0)
    on = params.safety_layer > 0.5  # off: physical limits and road edges only
    visible = others & (jnp.abs(ds) <= d_max) & on
    gap = jnp.abs(ds) - 0.5 * (le + state.length)
    half_w = 0.5 * (we + state.width) + params.margin_d
    overlap = jnp.abs(state.d - de) < half_w
    # for the speed bounds, also those about to share the ego's band (see below)
    longitudinal = overlap | entering_band(road, state, de, half_w, ve / b)
    ahead = ds >= 0.0

    lead = visible & longitudinal & ahead
    v_hi = jnp.min(jnp.where(lead, max_follower_speed(gap, state.v, b, xs), BIG))
    occluded = max_follower_speed(d_max - 0.5 * le, 0.0, b, xs)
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
    return dv_lo, dv_hi, dd_lo, dd_hi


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
