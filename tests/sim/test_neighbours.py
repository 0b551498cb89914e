"""Neighbour search equals a brute-force NumPy reference on random states."""

import jax
import numpy as np
import pytest

from optdrive.sim import SimConfig
from optdrive.sim.neighbours import BIG, lane_neighbours, nearest_in_lanes, occupancy
from optdrive.sim.road import make_road
from optdrive.sim.scenarios import make_state

CFG = SimConfig(n_vehicles=24)
ROAD = make_road(CFG)


def random_state(rng, n=24, n_valid=18):
    L = ROAD.length
    s = rng.uniform(0, L, n)
    s[:4] = rng.choice([0.5, L - 0.5, 1.0, L - 2.0], 4)  # wrap-around cases
    d = rng.uniform(0.9, ROAD.width - 0.9, n)
    return make_state(
        ROAD,
        *(
            np.asarray(x)
            for x in (
                s,
                d,
                rng.uniform(0, 35, n),
                rng.uniform(4, 5, n),
                rng.uniform(1.6, 2.1, n),
                np.arange(n) < n_valid,
                np.ones(n, np.int32),
                np.full(n, 30.0),
                rng.integers(0, 3, n),
            )
        ),
    )


def reference(state):
    st = jax.tree_util.tree_map(np.asarray, state)
    n, L, nl = st.s.shape[0], ROAD.length, ROAD.n_lanes
    occ = np.asarray(occupancy(ROAD, state))
    lead = np.full((n, nl), n)
    lgap = np.full((n, nl), BIG)
    foll = np.full((n, nl), n)
    fgap = np.full((n, nl), BIG)
    ldist = np.full((n, nl), np.inf)
    fdist = np.full((n, nl), np.inf)
    for i in range(n):
        for j in range(n):
            if i == j or not (st.valid[i] and st.valid[j]):
                continue
            fwd = (float(st.s[j]) - float(st.s[i])) % L  # cyclic distance ahead
            if fwd == 0 and j < i:
                fwd = L  # equal s: the larger index is ahead
            for lane in range(nl):
                if not occ[j, lane]:
                    continue
                # nearest centre; ties: lowest index leads, highest index follows
                if fwd < ldist[i, lane]:
                    lead[i, lane], ldist[i, lane] = j, fwd
                if L - fwd <= fdist[i, lane]:
                    foll[i, lane], fdist[i, lane] = j, L - fwd
    for i in range(n):
        for lane in range(nl):
            if lead[i, lane] < n:
                lgap[i, lane] = ldist[i, lane] - 0.5 * (st.length[i] + st.length[lead[i, lane]])
            if foll[i, lane] < n:
                fgap[i, lane] = fdist[i, lane] - 0.5 * (st.length[i] + st.length[foll[i, lane]])
    return lead, lgap, foll, fgap


@pytest.mark.parametrize("method", ["sorted", "pairwise"])
@pytest.mark.parametrize("seed", range(6))
def test_lane_neighbours_match_brute_force(seed, method):
    rng = np.random.default_rng(seed)
    state = random_state(rng, n_valid=[18, 24, 3, 1, 2, 18][seed])
    if seed == 5:  # exact ties in s
        state = state.replace(s=state.s.at[5].set(state.s[6]).at[7].set(state.s[6]))
    nb = jax.jit(lambda st: lane_neighbours(ROAD, st, method))(state)
    lead, lgap, foll, fgap = reference(state)
    np.testing.assert_array_equal(np.asarray(nb.lead_idx), lead)
    np.testing.assert_array_equal(np.asarray(nb.foll_idx), foll)
    np.testing.assert_allclose(np.asarray(nb.lead_gap), lgap, rtol=1e-5, atol=5e-3)
    np.testing.assert_allclose(np.asarray(nb.foll_gap), fgap, rtol=1e-5, atol=5e-3)


@pytest.mark.parametrize("seed", range(4))
def test_nearest_in_lanes_match_brute_force(seed):
    state = random_state(np.random.default_rng(100 + seed))
    st = jax.tree_util.tree_map(np.asarray, state)
    lanes = np.array([0, 1, 2])
    d_max, k = 150.0, 2
    a_idx, a_ds, b_idx, b_ds = nearest_in_lanes(ROAD, state, lanes, k, d_max)
    L = ROAD.length
    for m, lane in enumerate(lanes):
        cands = []
        for j in range(1, st.s.shape[0]):
            if not st.valid[j] or int(np.clip(st.d[j] // ROAD.lane_width, 0, 2)) != lane:
                continue
            ds = (st.s[j] - st.s[0]) % L
            ds = ds - L if ds > L / 2 else ds
            if abs(ds) <= d_max:
                cands.append((abs(ds), ds, j))
        ahead = sorted(c for c in cands if c[1] >= 0)[:k]
        behind = sorted(c for c in cands if c[1] < 0)[:k]
        for slot in range(k):
            if slot < len(ahead):
                assert int(a_idx[m, slot]) == ahead[slot][2]
                assert float(a_ds[m, slot]) == pytest.approx(ahead[slot][1], abs=2e-3)
            else:
                assert int(a_idx[m, slot]) == st.s.shape[0]
            if slot < len(behind):
                assert int(b_idx[m, slot]) == behind[slot][2]
                assert float(b_ds[m, slot]) == pytest.approx(behind[slot][1], abs=2e-3)
            else:
                assert int(b_idx[m, slot]) == st.s.shape[0]
