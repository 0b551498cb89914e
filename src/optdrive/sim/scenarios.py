"""Initial states: random traffic at a density, the overtaking benchmark, a cut-in.

Every scenario is O(N) (no neighbour search): reset also runs inside every auto-resetting
step, so it must stay cheap. Neighbours in a lane are known by construction (slots).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from optdrive.sim.road import Road
from optdrive.sim.state import EGO, IDM, RULE_FAST, RULE_NORMAL, RULE_SLOW, SimState


def _sizes(key, params, n):
    k1, k2 = jax.random.split(key)
    length = jax.random.uniform(k1, (n,), minval=params.length_min, maxval=params.length_max)
    width = jax.random.uniform(k2, (n,), minval=params.width_min, maxval=params.width_max)
    return length, width


def _desired_speeds(key, params, kind):
    """Desired speed (m/s) per kind: IDM at the limit, rule types at limit + U[lo, hi]."""
    u = jax.random.uniform(key, kind.shape)
    lo = jnp.select(
        [kind == RULE_SLOW, kind == RULE_NORMAL, kind == RULE_FAST],
        [params.rule_slow_lo, params.rule_normal_lo, params.rule_fast_lo],
        0.0,
    )
    hi = jnp.select(
        [kind == RULE_SLOW, kind == RULE_NORMAL, kind == RULE_FAST],
        [params.rule_slow_hi, params.rule_normal_hi, params.rule_fast_hi],
        0.0,
    )
    return params.speed_limit + lo + u * (hi - lo)


def make_state(road, s, d, v, length, width, valid, kind, v_des, target_lane) -> SimState:
    """A SimState from per-vehicle arrays (N,); bounds are zero until Env.with_bounds."""
    n = s.shape[0]
    return SimState(
        s=road.wrap(s).astype(jnp.float32),
        d=d.astype(jnp.float32),
        gamma=jnp.zeros(n, jnp.float32),
        v=v.astype(jnp.float32),
        length=length.astype(jnp.float32),
        width=width.astype(jnp.float32),
        valid=valid,
        kind=kind.astype(jnp.int32),
        v_des=v_des.astype(jnp.float32),
        target_lane=target_lane.astype(jnp.int32),
        t=jnp.zeros((), jnp.int32),
        other_collisions=jnp.zeros((), jnp.int32),
        colliding=jnp.zeros(n, bool),
        ego_collided=jnp.zeros((), bool),
        bounds=jnp.zeros(4, jnp.float32),
    )


def random_traffic(key, road: Road, config, params) -> SimState:
    """Random traffic: density and mix drawn from params, equal spacing with jitter per lane.

    Vehicle i drives in lane (ego lane + i) mod n_lanes at slot i // n_lanes. Speeds are
    capped so the braking criterion holds with the slot ahead at the smallest possible gap.
    """
    n, nl = config.n_vehicles, road.n_lanes
    keys = jax.random.split(key, 10)
    density = jax.random.uniform(keys[0], minval=params.density_min, maxval=params.density_max)
    n_active = jnp.clip(jnp.round(density * nl * road.length / 1000.0) + 1, 1, n).astype(jnp.int32)
    idx = jnp.arange(n)
    valid = idx < n_active
    ego_lane = jax.random.randint(keys[1], (), 0, nl)
    lane = (ego_lane + idx) % nl
    slot = idx // nl
    per_lane = (n_active - 1 - (lane - ego_lane) % nl) // nl + 1  # active vehicles in each lane
    spacing = road.length / jnp.maximum(per_lane, 1)
    jit = params.spacing_jitter * spacing * jax.random.uniform(keys[2], (n,), minval=-1, maxval=1)
    s0 = jax.random.uniform(keys[3], (), minval=0.0, maxval=road.length)
    s = s0 + slot * spacing + jnp.where(idx == 0, 0.0, jit)
    length, width = _sizes(keys[4], params, n)

    rule_frac = jax.random.uniform(
        keys[5], minval=params.rule_frac_min, maxval=params.rule_frac_max
    )
    is_rule = jax.random.uniform(keys[6], (n,)) < rule_frac
    rule_type = jax.random.randint(keys[7], (n,), RULE_SLOW, RULE_FAST + 1)
    kind = jnp.where(idx == 0, EGO, jnp.where(is_rule, rule_type, IDM))
    v_des = _desired_speeds(keys[8], params, kind)
    v_lo = params.init_speed_min * params.speed_limit
    v = jax.random.uniform(
        jax.random.fold_in(key, 1),
        (n,),
        minval=v_lo,
        maxval=params.init_speed_max * params.speed_limit,
    )
    gap_min = spacing * (1.0 - 2.0 * params.spacing_jitter) - params.length_max
    v_cap = jnp.sqrt(v_lo**2 + 2.0 * params.brake_b * jnp.maximum(gap_min - params.x_safe, 0.0))
    v = jnp.minimum(v, v_cap)
    v_cap_ego = jnp.maximum(v_cap - params.margin_v, 0.0)
    v = jnp.where(idx == 0, jnp.minimum(v, v_cap_ego), v)
    d = road.lane_center(lane)
    return make_state(road, s, d, v, length, width, valid, kind, v_des, lane)


def overtaking(key, road: Road, config, params) -> SimState:
    """The ego at the limit in the rightmost lane, 80 m behind one vehicle driving 20 m/s.

    That vehicle is a rule-based slow driver wanting 20 m/s: with no leader it never changes
    lanes (an IDM/MOBIL one would yield to the faster ego by moving left), so the ego has to
    overtake it."""
    n = config.n_vehicles
    idx = jnp.arange(n)
    length, width = _sizes(key, params, n)
    valid = idx < 2
    s = jnp.where(idx == 1, 80.0, 0.0) + 0.0 * idx
    v = jnp.where(idx == 0, params.speed_limit, 20.0) + 0.0 * idx
    kind = jnp.where(idx == 0, EGO, RULE_SLOW)
    lane = jnp.zeros(n, jnp.int32)
    return make_state(road, s, road.lane_center(lane), v, length, width, valid, kind, v, lane)


def cut_in(key, road: Road, config, params) -> SimState:
    """The ego at 28 m/s in the rightmost lane; 35 m ahead in the next lane a vehicle at 24 m/s
    steers into the ego's lane at once (needs >= 2 lanes).

    35 m is about the closest cut-in the braking criterion allows the traffic (a bumper gap of
    30-31 m: 30 + (24^2 - 28^2) / 2b = 9 m >= x_safe); at 25 m the vehicle would turn back,
    as traffic lane changes keep the criterion with the ego (sim.traffic)."""
    n = config.n_vehicles
    idx = jnp.arange(n)
    length, width = _sizes(key, params, n)
    valid = idx < 2
    s = jnp.where(idx == 1, 35.0, 0.0) + 0.0 * idx
    v = jnp.where(idx == 0, 28.0, 24.0) + 0.0 * idx
    kind = jnp.where(idx == 0, EGO, IDM)
    lane = jnp.where(idx == 1, min(1, road.n_lanes - 1), 0)
    target = jnp.zeros(n, jnp.int32)
    return make_state(road, s, road.lane_center(lane), v, length, width, valid, kind, v, target)


SCENARIO_FNS = {"random": random_traffic, "overtaking": overtaking, "cut_in": cut_in}
