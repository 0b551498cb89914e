"""The simulator state: per-vehicle arrays of shape (..., N) with a validity mask.

Vehicle 0 is the ego. Invalid slots are kept (fixed shapes) but ignored by every query.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
from flax import struct

# policy kinds (per vehicle); rule-based drivers come in three speed types
EGO, IDM, RULE_SLOW, RULE_NORMAL, RULE_FAST = 0, 1, 2, 3, 4
KIND_NAMES = ("ego", "idm", "rule_slow", "rule_normal", "rule_fast")


@struct.dataclass
class SimState:
    """Array state of one environment (add leading axes for batches)."""

    s: jax.Array  # (N,) arc length along the reference line, in [0, road.length) (m)
    d: jax.Array  # (N,) lateral offset from the right road edge (m)
    gamma: jax.Array  # (N,) heading relative to the road tangent (rad)
    v: jax.Array  # (N,) speed (m/s)
    length: jax.Array  # (N,) (m)
    width: jax.Array  # (N,) (m)
    valid: jax.Array  # (N,) bool
    kind: jax.Array  # (N,) int32, one of EGO, IDM, RULE_*
    v_des: jax.Array  # (N,) desired speed of traffic (m/s)
    target_lane: jax.Array  # (N,) int32 lane that traffic steers to
    t: jax.Array  # () int32 MDP steps since reset
    other_collisions: jax.Array  # () int32 collisions of other vehicles this episode
    colliding: jax.Array  # (N,) bool box overlaps a lane leader's box or leaves the road
    ego_collided: jax.Array  # () bool
    bounds: jax.Array  # (4,) the ego's (dv_lo, dv_hi, dd_lo, dd_hi) at this state (m/s, m)

    @property
    def n(self) -> int:
        return self.s.shape[-1]


def ego_mask(n: int) -> jax.Array:
    """(N,) bool, True at the ego's index 0."""
    return jnp.arange(n) == 0
