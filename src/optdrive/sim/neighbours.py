"""Nearest vehicles ahead and behind, per lane, on a closed road (wrap-around included).

Two implementations with the same semantics (see `lane_neighbours`):
- "pairwise": an (N, N) matrix of cyclic distances reduced with masked minima per lane
  (indices by a second masked minimum: argmin is slow on CPU XLA);
- "sorted": one ordering of the vehicles per step, shared by every query, with cumulative
  min / max scans per lane. `optdrive bench sim --neighbours` compares them.
No search per query and no Python loop over vehicles in either.
"""

from __future__ import annotations

import jax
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
    """Cyclic distances between vehicles on the loop, each (N, N) (m).

    ahead[i, j] in [0, L): arc length from i forward to j; behind[i, j] = L - ahead[i, j].
    Vehicles are ordered by (s, index), so for equal s the larger index is ahead at 0.
    Also returns the mask of valid, distinct pairs.
    """
    n, length = state.n, road.length
    idx = jnp.arange(n)
    f = state.s[None, :] - state.s[:, None]
    f = jnp.where(f < 0.0, f + length, f)
    tie_behind = (f == 0.0) & (idx[None, :] < idx[:, None])
    ahead = jnp.where(tie_behind, length, f)
    behind = length - ahead
    pair = state.valid[:, None] & state.valid[None, :] & (idx[:, None] != idx[None, :])
    return ahead, behind, pair


def _masked_nearest(gap, mask, axis, last=False):
    """Min of `gap` where `mask` along `axis`, and the first (or last) index reaching it.

    The index is N where the mask is empty.
    """
    n = gap.shape[axis]
    best = jnp.min(jnp.where(mask, gap, BIG), axis=axis)
    idx = jnp.arange(n).reshape([-1 if a == axis else 1 for a in range(gap.ndim)])
    hit = mask & (gap == jnp.expand_dims(best, axis))
    if last:
        pick = jnp.max(jnp.where(hit, idx, -1), axis=axis)
        pick = jnp.where(pick < 0, n, pick)
    else:
        pick = jnp.min(jnp.where(hit, idx, n), axis=axis)
    return pick.astype(jnp.int32), best


def lane_neighbours_pairwise(road: Road, state: SimState) -> LaneNeighbours:
    """Leader and follower of each vehicle in each lane: masked minima over (N, N, lanes).

    The leader is the occupant of the lane with the nearest centre ahead along the loop
    (any distance), the follower the nearest behind; with one other occupant it is both.
    Equal distances resolve as in the (s, index) order: the lowest index leads, the
    highest index follows.
    """
    ahead, behind, pair = pair_geometry(road, state)
    m = pair[:, :, None] & occupancy(road, state)[None, :, :]  # (N_i, N_j, L)
    lead_idx, lead_d = _masked_nearest(ahead[:, :, None], m, axis=1)
    foll_idx, foll_d = _masked_nearest(behind[:, :, None], m, axis=1, last=True)
    n = state.n
    own = 0.5 * state.length[:, None]
    lead_gap = lead_d - own - 0.5 * state.length[jnp.minimum(lead_idx, n - 1)]
    foll_gap = foll_d - own - 0.5 * state.length[jnp.minimum(foll_idx, n - 1)]
    return _finish(state, lead_idx, lead_gap, foll_idx, foll_gap)


def _finish(state, lead_idx, lead_gap, foll_idx, foll_gap) -> LaneNeighbours:
    """Mask out missing neighbours (and invalid vehicles): index N, gap BIG."""
    n = state.n
    has_l = state.valid[:, None] & (lead_idx < n)
    has_f = state.valid[:, None] & (foll_idx < n)
    return LaneNeighbours(
        lead_idx=jnp.where(has_l, lead_idx, n).astype(jnp.int32),
        lead_gap=jnp.where(has_l, lead_gap, BIG),
        foll_idx=jnp.where(has_f, foll_idx, n).astype(jnp.int32),
        foll_gap=jnp.where(has_f, foll_gap, BIG),
    )


def sort_order(state: SimState):
    """Rank (N,) of each vehicle in the (s, index) order, and the order (N,) itself.

    Ranks come from one pairwise comparison pass (cheaper than a sort on CPU at N ~ 50),
    counted by a dot with ones (exact: integers <= N): XLA:CPU rewrites the same count as
    a sum into a slow reduce-window (a 5 % slower env step, measured side by side).
    """
    n = state.n
    idx = jnp.arange(n)
    s = state.s
    before = (s[None, :] < s[:, None]) | (
        (s[None, :] == s[:, None]) & (idx[None, :] < idx[:, None])
    )
    rank = jnp.dot(before.astype(jnp.float32), jnp.ones(n, jnp.float32)).astype(jnp.int32)
    order = jnp.zeros(n, jnp.int32).at[rank].set(idx.astype(jnp.int32))
    return rank, order


def lane_neighbours_sorted(road: Road, state: SimState) -> LaneNeighbours:
    """Leader and follower of each vehicle in each lane from one ordering of the vehicles.

    In (s, index) order, the leader in lane l is the next occupant of l (cyclically) and
    the follower the previous one: a reverse cumulative min / forward cumulative max of
    occupant positions per lane. Same semantics as lane_neighbours_pairwise.
    """
    n, length = state.n, road.length
    nl = road.n_lanes
    rank, order = sort_order(state)
    pos = jnp.arange(n, dtype=jnp.int32)[:, None]
    occ = occupancy(road, state)[order]  # (N sorted, L)
    table = jnp.stack([state.s, state.length], axis=1)[order]  # (N sorted, 2)

    # next occupant (reverse cummin) and previous occupant (cummax) in one associative
    # scan: the reverse scan runs forward on flipped rows. (lax.cummin lowers to an
    # O(N^2) reduce-window on CPU; the scan is O(N log N).)
    fwd_min = jnp.where(occ, pos, n)[::-1]
    fwd_max = jnp.where(occ, pos, -1)
    is_min = jnp.arange(2 * nl) < nl
    scanned = jax.lax.associative_scan(
        lambda a, b: jnp.where(is_min, jnp.minimum(a, b), jnp.maximum(a, b)),
        jnp.concatenate([fwd_min, fwd_max], axis=1),
        axis=0,
    )
    nxt_incl, prv_incl = scanned[::-1, :nl], scanned[:, nl:]
    nxt = jnp.concatenate([nxt_incl[1:], jnp.full((1, nl), n, jnp.int32)])
    lead_wrap = nxt >= n
    lead_pos = jnp.where(lead_wrap, nxt_incl[0:1], nxt)  # first occupant after wrapping
    prv = jnp.concatenate([jnp.full((1, nl), -1, jnp.int32), prv_incl[:-1]])
    foll_wrap = prv < 0
    foll_pos = jnp.where(foll_wrap, prv_incl[-1:], prv)

    both = jnp.stack([lead_pos, foll_pos], axis=-1)  # (N sorted, L, 2)
    ok = (both >= 0) & (both < n) & (both != pos[:, :, None])  # an occupant, not oneself
    safe = jnp.clip(both, 0, n - 1)
    got = table[safe]  # (N sorted, L, 2, 2)
    wrap = jnp.stack([lead_wrap, foll_wrap], axis=-1)
    sign = jnp.array([1.0, -1.0])
    dist = sign * (got[..., 0] - table[:, None, None, 0]) + jnp.where(wrap, length, 0.0)
    gap = dist - 0.5 * (got[..., 1] + table[:, None, None, 1])
    idx = jnp.where(ok, order[safe], n)
    # back from sorted positions to vehicle indices: one gather of the stacked results
    res = jnp.stack([gap, idx.astype(jnp.float32)], axis=-1)[rank]  # (N, L, 2, 2)
    ids = res[..., 1].astype(jnp.int32)
    return _finish(state, ids[..., 0], res[..., 0, 0], ids[..., 1], res[..., 1, 0])


NEIGHBOUR_FNS = {"sorted": lane_neighbours_sorted, "pairwise": lane_neighbours_pairwise}


def lane_neighbours(road: Road, state: SimState, method: str = "sorted") -> LaneNeighbours:
    """Leader and follower of each vehicle in each lane, by lane occupancy (see occupancy)."""
    return NEIGHBOUR_FNS[method](road, state)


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
