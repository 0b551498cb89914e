"""Hand-built states for simulator tests."""

import jax.numpy as jnp
import numpy as np

from optdrive.sim.scenarios import make_state
from optdrive.sim.state import EGO, IDM


def build(road, vehicles, n=None, params=None):
    """State from a list of dicts with keys s, lane (or d), v, and optional kind, v_des,
    target_lane, length, width. Vehicle 0 is the ego. Extra slots up to n are invalid."""
    n = n or len(vehicles)
    s = np.zeros(n, np.float32)
    d = np.full(n, road.lane_center(0), np.float32)
    v = np.zeros(n, np.float32)
    length = np.full(n, 4.5, np.float32)
    width = np.full(n, 1.8, np.float32)
    valid = np.zeros(n, bool)
    kind = np.full(n, IDM, np.int32)
    v_des = np.full(n, 30.0, np.float32)
    tl = np.zeros(n, np.int32)
    for i, veh in enumerate(vehicles):
        s[i] = veh["s"]
        lane = veh.get("lane", 0)
        d[i] = veh.get("d", float(road.lane_center(lane)))
        v[i] = veh.get("v", 25.0)
        length[i] = veh.get("length", 4.5)
        width[i] = veh.get("width", 1.8)
        valid[i] = True
        kind[i] = veh.get("kind", EGO if i == 0 else IDM)
        v_des[i] = veh.get("v_des", 30.0)
        tl[i] = veh.get("target_lane", lane)
    return make_state(
        road, *(jnp.asarray(x) for x in (s, d, v, length, width, valid, kind, v_des, tl))
    )
