"""The ego's augmented observation (hwsim's augmented state), normalised to about [-1, 1].

Layout (n_obs_vehicles = k):
  ego (8): gap to the right edge, gap to the left edge (/ W), speed limit (/ 30 m/s),
           v_long, v_lat (/ speed limit), heading error (/ 0.1 rad), length (/ 5 m),
           width (/ 2 m)
  for each lane offset -1, 0, +1 (2 + 4 * 2k):
           centre offset c (/ lane width; c = c0 where the lane does not exist),
           lane width (/ lane width; 0 where the lane does not exist),
           k ahead then k behind, each: longitudinal offset (/ D_MAX), lateral offset
           (/ lane width), bumper gap (/ D_MAX), relative speed (/ speed limit).
           Empty slots hold a phantom at +-D_MAX in the lane centre driving at the limit.
  bounds (4): dv_lo, dv_hi (/ speed limit), dd_lo, dd_hi (/ lane width)
"""

from __future__ import annotations

import jax.numpy as jnp

from optdrive.sim.neighbours import nearest_in_lanes
from optdrive.sim.road import Road
from optdrive.sim.state import SimState

EGO_FEATURES = 8
BOUND_FEATURES = 4
VEHICLE_FEATURES = 4


def obs_size(config) -> int:
    """Length of the observation vector for a SimConfig."""
    per_lane = 2 + 2 * config.n_obs_vehicles * VEHICLE_FEATURES
    return EGO_FEATURES + 3 * per_lane + BOUND_FEATURES


def observe(road: Road, config, params, state: SimState, bounds) -> jnp.ndarray:
    """Observation (obs_size(config),) float32 of the ego in `state` with its `bounds`."""
    k, dmax = config.n_obs_vehicles, config.d_max
    lw, vlim = road.lane_width, params.speed_limit
    de, ve, ge = state.d[0], state.v[0], state.gamma[0]
    le, we = state.length[0], state.width[0]
    lane_e = road.lane_of(de)
    offsets = jnp.array([-1, 0, 1])
    lanes = lane_e + offsets
    exists = (lanes >= 0) & (lanes < road.n_lanes)
    c0 = road.lane_center(lane_e) - de
    c = jnp.where(exists, road.lane_center(lanes) - de, c0)  # (3,)

    # heading of the velocity is the heading error; slip is omitted (unknown to a sensor)
    ego = jnp.stack(
        [
            (de - 0.5 * we) / road.width,
            (road.width - de - 0.5 * we) / road.width,
            vlim / 30.0,
            ve * jnp.cos(ge) / vlim,
            ve * jnp.sin(ge) / vlim,
            ge / 0.1,
            le / 5.0,
            we / 2.0,
        ]
    )

    a_idx, a_ds, b_idx, b_ds = nearest_in_lanes(road, state, lanes, k, dmax)
    idx = jnp.concatenate([a_idx, b_idx], axis=1)  # (3, 2k)
    ds = jnp.concatenate([a_ds, b_ds], axis=1)
    sign = jnp.concatenate([jnp.ones(k), -jnp.ones(k)])[None, :]
    real = (jnp.abs(ds) < 0.5e6) & exists[:, None]
    safe_idx = jnp.minimum(idx, state.n - 1)
    lon = jnp.where(real, ds, sign * dmax)
    lat = jnp.where(real, state.d[safe_idx] - de, c[:, None])
    other_len = jnp.where(real, state.length[safe_idx], le)
    gap = jnp.abs(lon) - 0.5 * (le + other_len)
    rel_v = jnp.where(real, state.v[safe_idx], vlim) - ve
    veh = jnp.stack([lon / dmax, lat / lw, gap / dmax, rel_v / vlim], axis=-1)  # (3, 2k, 4)
    lane_feats = jnp.concatenate(
        [(c / lw)[:, None], exists.astype(jnp.float32)[:, None], veh.reshape(3, -1)], axis=1
    )
    dv_lo, dv_hi, dd_lo, dd_hi = bounds
    bnd = jnp.stack([dv_lo / vlim, dv_hi / vlim, dd_lo / lw, dd_hi / lw])
    return jnp.concatenate([ego, lane_feats.reshape(-1), bnd]).astype(jnp.float32)
