"""Nearest vehicles ahead and behind, per lane, on a closed road (wrap-around included).

Masked pairwise gaps: one (N, N) matrix of signed arc lengths per environment, reduced
with masked minima per lane. No search per query and no Python loop over vehicles.
Indices are recovered with a second masked minimum (argmin is slow on CPU XLA).
"""

from __future__ import annotations

import jax.numpy as jnp
from flax import struct

from optdrive.sim.road import Road
from optdrive.sim.state import SimState

BIG = 1e6


@struct.dataclass
class LaneNeighbours:
    """Leader and follower of every vehicle in every lane (absolute lane index)."""

    lead_idx: jnp.ndarray  # (N, n_lanes) int32, N where there is none
    lead_gap: jnp.ndarray  # (N, n_lanes) bumper gap (m), BIG where there is none
    foll_idx: jnp.ndarray  # (N, n_lanes) int32
    foll_gap: jnp.ndarray  # (N, n_lanes) (m)


def occupancy(road: Road, state: SimState):
    """(N, n_lanes) bool: lanes a vehicle's box overlaps, plus the lane it steers to."""
    lanes = jnp.arange(road.n_lanes)
    lo = road.lane_of(state.d - 0.5 * state.width)
    hi = road.lane_of(state.d + 0.5 * state.width)
    box = (lanes[None, :] >= lo[:, None]) & (lanes[None, :] <= hi[:, None])
    target = lanes[None, :] == state.target_lane[:, None]
    return (box | target) & state.valid[:, None]


def pair_geometry(road: Road, state: SimState):
    """Signed arc length ds[i, j] from i to j, bumper gap |ds| - (L_i + L_j)/2, ahead mask.

    Each of shape (N, N). Ties (ds == 0) count as ahead for the larger index, so every
    pair is ordered consistently.
    """
    n = state.n
    ds = road.delta_s(state.s[:, None], state.s[None, :])
    idx = jnp.arange(n)
    ahead = (ds > 0.0) | ((ds == 0.0) & (idx[None, :] > idx[:, None]))
    gap = jnp.abs(ds) - 0.5 * (state.length[:, None] + state.length[None, :])
    pair = state.valid[:, None] & state.valid[None, :] & (idx[:, None] != idx[None, :])
    return ds, gap, ahead, pair


def _masked_nearest(gap, mask, axis):
    """Min of `gap` where `mask` along `axis`, and the first index reaching it (N if none)."""
    n = gap.shape[axis]
    best = jnp.min(jnp.where(mask, gap, BIG), axis=axis)
    idx = jnp.arange(n).reshape([-1 if a == axis else 1 for a in range(gap.ndim)])
    hit = mask & (gap == jnp.expand_dims(best, axis))
    first = jnp.min(jnp.where(hit, idx, n), axis=axis)
    return first.astype(jnp.int32), best


def lane_neighbours(road: Road, state: SimState) -> LaneNeighbours:
    """Leader and follower of each vehicle in each lane, by lane occupancy (see occupancy)."""
    _, gap, ahead, pair = pair_geometry(road, state)
    occ = occupancy(road, state)  # (N_j, L)
    m = pair[:, :, None] & occ[None, :, :]  # (N_i, N_j, L)
    g = gap[:, :, None]
    lead_idx, lead_gap = _masked_nearest(g, m & ahead[:, :, None], axis=1)
    foll_idx, foll_gap = _masked_nearest(g, m & ~ahead[:, :, None], axis=1)
    return LaneNeighbours(lead_idx, lead_gap, foll_idx, foll_gap)


def nearest_in_lanes(road: Road, state: SimState, lanes, k: int, d_max: float):
    """The k nearest vehicles ahead and behind the ego in each of `lanes` (M,) int.

    Membership by the lane of a vehicle's centre; only vehicles within d_max count.
    Returns (ahead_idx, ahead_ds, behind_idx, behind_ds), each (M, k); idx is N and
    |ds| is BIG in empty slots; ds is the signed arc length from the ego (m).
    """
    n = state.n
    ds = road.delta_s(state.s[0], state.s)  # (N,)
    idx = jnp.arange(n)
    lane = road.lane_of(state.d)
    base = state.valid & (idx != 0) & (jnp.abs(ds) <= d_max)
    in_lane = base[None, :] & (lane[None, :] == lanes[:, None])  # (M, N)
    ahead = ds >= 0.0

    def k_nearest(mask, dist):
        ids, dists = [], []
        for _ in range(k):  # k is tiny and static
            i, dmin = _masked_nearest(dist, mask, axis=1)
            ids.append(i)
            dists.append(dmin)
            mask = mask & (idx[None, :] != i[:, None])
        return jnp.stack(ids, axis=1), jnp.stack(dists, axis=1)

    dist = jnp.broadcast_to(jnp.abs(ds)[None, :], in_lane.shape)
    a_idx, a_d = k_nearest(in_lane & ahead[None, :], dist)
    b_idx, b_d = k_nearest(in_lane & ~ahead[None, :], dist)
    return a_idx, a_d, b_idx, -b_d
