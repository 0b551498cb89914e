"""Option policies: the low-level references (Delta-v, Delta-d) each option hands to the
motion controllers, safe and comfortable by design.

- emergency: the targets' change, i.e. brake as hard as the bounds allow, keep d if safe;
- maintain: (0, 0);
- velocity change: Delta-v towards v_T with |a| <= accel_comfort (a = k_v Delta-v), d kept;
- lane change: speed kept, Delta-d from `lane_change_reference` (about 5 s at 30 m/s,
  monotone, no overshoot).
Every reference is finally clipped to the state's bounds.
"""

from __future__ import annotations

import jax.numpy as jnp

from optdrive.options.core import LL, LR, N_OPTIONS, VD, VI, E, OptionStatus
from optdrive.options.lane_change import lane_change_reference
from optdrive.sim.road import Road


def references(road: Road, params, oparams, state, st: OptionStatus, dt: float):
    """(Delta-v (6,), Delta-d (6,)) of every option in `state` on `road`, clipped to the
    bounds."""
    v, d, gamma, length = state.v[0], state.d[0], state.gamma[0], state.length[0]
    dv_lo, dv_hi, dd_lo, dd_hi = state.bounds
    idx = jnp.arange(N_OPTIONS)
    is_vel = (idx == VD) | (idx == VI)
    is_lane = (idx == LL) | (idx == LR)
    a_max = oparams.accel_comfort / params.k_v
    dv = jnp.where(is_vel, jnp.clip(st.v_t - v, -a_max, a_max), 0.0)
    lat = lane_change_reference(
        st.d_t - d, v, gamma, length, params, dt, lane_width=road.lane_width
    )
    dd = jnp.where(is_lane, lat, 0.0)
    dv = jnp.where(idx == E, st.v_t - v, dv)
    dd = jnp.where(idx == E, st.d_t - d, dd)
    return jnp.clip(dv, dv_lo, dv_hi), jnp.clip(dd, dd_lo, dd_hi)
