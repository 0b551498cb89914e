"""Collisions: overlapping boxes or leaving the road.

A vehicle's box is its rectangle turned by its heading error gamma in the road frame
(s, d), treated as flat over a vehicle's length. Two boxes collide where their rectangles
overlap (separating axes). The road-aligned box that encloses a turned one
(`half_extents`) is what the safety bounds keep apart (sim.safety): conservative, but as a
collision test it flagged vehicles that did not touch: a 7-12 m vehicle turned 0.05 rad
"hit" one ahead in the next lane whose rectangle was about 0.35 m clear of its own. Leaving the
road is exact with the enclosing box: its lateral extent is the rectangle's.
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


def _reach(length, width, gamma, ax_s, ax_d):
    """Half the projection (...) (m) of a turned rectangle onto a unit axis (ax_s, ax_d)."""
    c, s = jnp.cos(gamma), jnp.sin(gamma)
    return 0.5 * (length * jnp.abs(c * ax_s + s * ax_d) + width * jnp.abs(c * ax_d - s * ax_s))


def boxes_overlap(ds, dd, l1, w1, g1, l2, w2, g2):
    """(...) bool: rectangle 2, centred (ds, dd) (m) from rectangle 1 in the road frame,
    overlaps rectangle 1 (lengths l, widths w (m), headings g (rad)). Separating axis test
    on the four edge normals; touching is not overlapping."""
    hit = True
    for g in (g1, g2):
        c, s = jnp.cos(g), jnp.sin(g)
        for ax_s, ax_d in ((c, s), (-s, c)):
            gap = jnp.abs(ds * ax_s + dd * ax_d)
            reach = _reach(l1, w1, g1, ax_s, ax_d) + _reach(l2, w2, g2, ax_s, ax_d)
            hit = hit & (gap < reach)
    return hit


def off_road(road: Road, state: SimState):
    """(N,) bool: the box crosses a road edge (valid vehicles only)."""
    _, lat = half_extents(state)
    return state.valid & ((state.d - lat < 0.0) | (state.d + lat > road.width))


def ego_collision(road: Road, state: SimState):
    """() bool: the ego's rectangle overlaps a valid vehicle's or its box leaves the road."""
    ds = road.delta_s(state.s[0], state.s)
    ln, w, g = state.length, state.width, state.gamma
    hit = boxes_overlap(ds, state.d - state.d[0], ln[0], w[0], g[0], ln, w, g)
    hit = hit & state.valid & (jnp.arange(state.n) != 0)
    return jnp.any(hit) | off_road(road, state)[0]


def colliding(road: Road, state: SimState, lead_idx):
    """(N,) bool: a valid vehicle whose rectangle overlaps a lane leader's, or off the road.

    `lead_idx` (N, n_lanes) are leaders per lane (from neighbours.lane_neighbours, index N
    where none). Two boxes that overlap share a lane and are adjacent in it, so checking
    leaders finds every collision in O(N * lanes) instead of O(N^2). Leaders found one
    step earlier are used for the new positions (vehicles move < 4 m per step).
    """
    n = state.n
    j = jnp.minimum(lead_idx, n - 1)
    has = lead_idx < n
    ds = road.delta_s(state.s[:, None], state.s[j])
    ln, w, g = state.length, state.width, state.gamma
    hit = boxes_overlap(
        ds, state.d[j] - state.d[:, None], ln[:, None], w[:, None], g[:, None], ln[j], w[j], g[j]
    )
    return state.valid & (jnp.any(hit & has, axis=1) | off_road(road, state))
