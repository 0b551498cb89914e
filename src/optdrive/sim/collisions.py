"""Collisions: overlapping boxes (longitudinal and lateral gap <= 0) or leaving the road.

Boxes are aligned with the road frame, their half extents grown by the heading error.
"""

from __future__ import annotations

import jax.numpy as jnp

from optdrive.sim.road import Road
from optdrive.sim.state import SimState


def half_extents(state: SimState):
    """Longitudinal and lateral half extents (N,) (m) of each box under its heading."""
    c, s = jnp.abs(jnp.cos(state.gamma)), jnp.abs(jnp.sin(state.gamma))
    lon = 0.5 * (state.length * c + state.width * s)
    lat = 0.5 * (state.length * s + state.width * c)
    return lon, lat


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


def other_collisions(road: Road, state: SimState):
    """() int32: pairs of other (non-ego) vehicles whose boxes overlap, plus off-road ones."""
    lon, lat = half_extents(state)
    ds = road.delta_s(state.s[:, None], state.s[None, :])
    hit = (jnp.abs(ds) < lon[:, None] + lon[None, :]) & (
        jnp.abs(state.d[:, None] - state.d[None, :]) < lat[:, None] + lat[None, :]
    )
    idx = jnp.arange(state.n)
    other = state.valid & (idx != 0)
    pairs = hit & other[:, None] & other[None, :] & (idx[:, None] < idx[None, :])
    return jnp.sum(pairs, dtype=jnp.int32) + jnp.sum(off_road(road, state) & other, dtype=jnp.int32)
