"""Collisions: overlapping boxes (longitudinal and lateral gap <= 0) or leaving the road.

Boxes are aligned with the road frame, their half extents grown by the heading error.
"""

from __future__ import annotations

import jax.numpy as jnp

from optdrive.sim.road import Road
from optdrive.sim.state import SimState


def box_half_extents(length, width, gamma):
    """Longitudinal and lateral half extents (...) (m) of a box turned gamma (rad)."""
    c, s = jnp.abs(jnp.cos(gamma)), jnp.abs(jnp.sin(gamma))
    return 0.5 * (length * c + width * s), 0.5 * (length * s + width * c)


def half_extents(state: SimState):
    """Longitudinal and lateral half extents (N,) (m) of each box under its heading."""
    return box_half_extents(state.length, state.width, state.gamma)


def off_road(road: Road, state: SimState):
    """(N,) bool: the box crosses a road edge (valid vehicles only)."""
    _, lat = half_extents(state)
    return state.valid & ((state.d - lat < 0.0) | (state.d + lat > road.width))


def ego_collision(road: Road, state: SimState):
    """() bool: the ego's box overlaps a valid vehicle's box or leaves the road."""
    lon, lat = half_extents(state)
    ds = road.delta_s(state.s[0], state.s)
    hit = (jnp.abs(ds) < lon[0] + lon) & (jnp.abs(state.d - state.d[0]) < lat[0] + lat)
    hit = hit & state.valid & (jnp.arange(state.n) != 0)
    return jnp.any(hit) | off_road(road, state)[0]


def colliding(road: Road, state: SimState, lead_idx):
    """(N,) bool: a valid vehicle whose box overlaps a lane leader's box, or is off the road.

    `lead_idx` (N, n_lanes) are leaders per lane (from neighbours.lane_neighbours, index N
    where none). Two boxes that overlap share a lane and are adjacent in it, so checking
    leaders finds every collision in O(N * lanes) instead of O(N^2). Leaders found one
    step earlier are used for the new positions (vehicles move < 4 m per step).
    """
    n = state.n
    lon, lat = half_extents(state)
    j = jnp.minimum(lead_idx, n - 1)
    has = lead_idx < n
    ds = road.delta_s(state.s[:, None], state.s[j])
    hit = (jnp.abs(ds) < lon[:, None] + lon[j]) & (
        jnp.abs(state.d[:, None] - state.d[j]) < lat[:, None] + lat[j]
    )
    return state.valid & (jnp.any(hit & has, axis=1) | off_road(road, state))
