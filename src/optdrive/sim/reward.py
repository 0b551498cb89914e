"""Reward: r = 1 - (w_F p_F + w_V p_V + w_C p_C + w_R p_R) / (w_F + w_V + w_C + w_R).

Each penalty lies in [0, 1]:
  p_F following distance: 1 - h / h_target for a time headway h below h_target (2 s),
  p_V speed away from the limit: |v - v_lim| / v_lim,
  p_C offset from the lane centre: |c0| / (lane width / 2),
  p_R not keeping right: lateral position of the ego between the rightmost and the
      leftmost lane centres (0 in the rightmost lane, 1 in the leftmost); with
      EnvParams.keep_right_rule = 1 only where the lane to the ego's right is open
      (`right_lane_open`), else 0: "keep right unless overtaking".
A collision of the ego gives -1 (and terminates the episode).
"""

from __future__ import annotations

import jax.numpy as jnp

from optdrive.sim.road import Road
from optdrive.sim.state import SimState


def ego_headway_gap(road: Road, state: SimState, d_max: float):
    """Bumper gap (m) to the nearest visible leader overlapping the ego laterally; d_max if none."""
    ds = road.delta_s(state.s[0], state.s)
    others = state.valid & (jnp.arange(state.n) != 0)
    overlap = jnp.abs(state.d - state.d[0]) < 0.5 * (state.width + state.width[0])
    lead = others & overlap & (ds >= 0.0) & (ds <= d_max)
    gap = ds - 0.5 * (state.length + state.length[0])
    return jnp.min(jnp.where(lead, gap, d_max))


def right_lane_open(road: Road, params, state: SimState):
    """() bool: the ego could return to the lane on its right without either driver there
    falling below the headway target: no other vehicle in that lane whose bumper gap is
    under headway_target x the ego's speed ahead of the ego, or under headway_target x
    its own speed behind it (alongside counts as both). True in the rightmost lane.

    This is the traffic rule "keep right unless overtaking": while the ego passes a
    vehicle on its right, or drives beside a queue there, moving right is not open."""
    lane = road.lane_of(state.d)
    beside = state.valid & (jnp.arange(state.n) != 0) & (lane == lane[0] - 1)
    ds = road.delta_s(state.s[0], state.s)
    half = 0.5 * (state.length + state.length[0])
    h = params.headway_target
    ahead = (ds >= 0.0) & (ds - half < h * state.v[0])
    behind = (ds < 0.0) & (-ds - half < h * state.v)
    return ~jnp.any(beside & (ahead | behind))


PENALTIES = ("p_f", "p_v", "p_c", "p_r")


def penalties(road: Road, params, v, d, gap, right_open) -> dict:
    """Penalties p_f, p_v, p_c, p_r (each shaped like v, in [0, 1]) of an ego at speed v
    (m/s) and lateral offset d (m), `gap` (m) behind its leader (ego_headway_gap), where
    `right_open` (bool, like v) says whether the lane to its right is open
    (right_lane_open; it matters only with params.keep_right_rule = 1)."""
    headway = gap / jnp.maximum(v, 1e-3)
    p_f = jnp.clip(1.0 - headway / params.headway_target, 0.0, 1.0)
    p_v = jnp.clip(jnp.abs(v - params.speed_limit) / params.speed_limit, 0.0, 1.0)
    c0 = road.lane_center(road.lane_of(d)) - d
    p_c = jnp.clip(jnp.abs(c0) / (0.5 * road.lane_width), 0.0, 1.0)
    span = max(road.width - road.lane_width, 1e-6)
    p_r = jnp.clip((d - 0.5 * road.lane_width) / span, 0.0, 1.0) if road.n_lanes > 1 else 0.0 * d
    exempt = (params.keep_right_rule > 0.5) & ~jnp.asarray(right_open, bool)
    p_r = jnp.where(exempt, 0.0, p_r)
    return {"p_f": p_f, "p_v": p_v, "p_c": p_c, "p_r": p_r}


def penalty_weights(params) -> dict:
    """Each penalty's share of the reward: w_i / (w_F + w_V + w_C + w_R), keyed p_*."""
    w = (params.w_f, params.w_v, params.w_c, params.w_r)
    return {k: wi / sum(w) for k, wi in zip(PENALTIES, w, strict=True)}


def reward_components(road: Road, params, state: SimState, d_max: float) -> dict:
    """Penalties p_f, p_v, p_c, p_r (each () in [0, 1]) of the ego in `state`."""
    gap = ego_headway_gap(road, state, d_max)
    right_open = right_lane_open(road, params, state)
    return penalties(road, params, state.v[0], state.d[0], gap, right_open)


def reward(params, comps: dict, collided):
    """Scalar reward from the penalties; -1 on a collision of the ego."""
    w = (params.w_f, params.w_v, params.w_c, params.w_r)
    p = (comps["p_f"], comps["p_v"], comps["p_c"], comps["p_r"])
    total = sum(wi * pi for wi, pi in zip(w, p, strict=True)) / sum(w)
    return jnp.where(collided, -1.0, 1.0 - total)
