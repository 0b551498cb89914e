"""The IDM/MOBIL ego: the conservative rule-based reference driver (no learning).

It drives the ego with the traffic's own IDM + MOBIL logic at the speed limit, and hands
the result to the environment as a normalised action, so the safety bounds still apply.
"""

from __future__ import annotations

import jax.numpy as jnp

from optdrive.sim.env import Env
from optdrive.sim.neighbours import lane_neighbours
from optdrive.sim.state import IDM, SimState
from optdrive.sim.traffic import traffic_actions


def idm_ego_action(env: Env, state: SimState, params) -> jnp.ndarray:
    """Normalised action (2,) of the IDM/MOBIL ego in `state` (single environment)."""
    as_idm = state.replace(
        kind=state.kind.at[0].set(IDM), v_des=state.v_des.at[0].set(params.speed_limit)
    )
    nb = lane_neighbours(env.road, as_idm)
    dv, dd, _ = traffic_actions(env.road, params, as_idm, nb)
    return env.reference_to_action(state, dv[0], dd[0], params)
