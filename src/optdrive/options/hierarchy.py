"""The four ways to drive as action interfaces over one simulator (paper, Fig. 4).

The master actions of each mode are defined in `optdrive.options.modes` (the registry). A
new option is chosen only where the active one terminates; the state's `mask` (also in
info["action_mask"]) says which choices are open. A choice outside the mask keeps the
active option, or takes the emergency option where none is active, and sets
info["option_overridden"].
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
from flax import struct

from optdrive.options.core import OptionParams, OptionStatus, status
from optdrive.options.modes import MODES, Mode, StepRefs, get_mode
from optdrive.options.references import references
from optdrive.sim.env import Env, select_tree
from optdrive.sim.state import SimState


@struct.dataclass
class HierState:
    """Simulator state plus the active options, the options' status in that state and the
    master choices open in it."""

    sim: SimState
    active: jnp.ndarray  # (2,) int32 option ids (longitudinal or single, lateral); -1: none
    status: OptionStatus  # of sim (cached: computed once per step)
    mask: jnp.ndarray  # (n_choices,) bool open master choices (see modes.MODES)


class HierarchicalEnv:
    """`Env` driven through one of the master-action interfaces (a `Mode` or its name).
    Pure methods."""

    def __init__(
        self, env: Env, mode: Mode | str = "continuous", oparams: OptionParams | None = None
    ):
        self.mode = get_mode(mode)
        self.env = env
        self.oparams = oparams or OptionParams()

    @property
    def default_params(self):
        return self.env.default_params

    def _status(self, sim: SimState, params) -> OptionStatus:
        """Status of the options this mode can choose (Safe of the others is not
        evaluated: they read unavailable; continuous mode uses none)."""
        return status(
            self.env.road, params, self.oparams, sim, self.env.config.d_max, self.mode.options
        )

    def action_mask(self, hs: HierState) -> jnp.ndarray:
        """Open master choices in `hs` (n_choices,) bool: the state's cached `mask`."""
        return hs.mask

    # ---- API ----------------------------------------------------------------------------
    def reset(self, key, params=None):
        params = self.default_params if params is None else params
        obs, sim = self.env.reset(key, params)
        return obs, self._hier_state(sim, -jnp.ones(2, jnp.int32), params)

    def _hier_state(self, sim: SimState, active, params) -> HierState:
        st = self._status(sim, params)
        return HierState(sim, active, st, self.mode.mask(st, active))

    def low_level(self, hs: HierState, action, params):
        """Master action -> (normalised low-level action (2,), new active ids, info)."""
        sim, st = hs.sim, hs.status
        dvs, dds = references(self.env.road, params, self.oparams, sim, st, self.env.config.dt)
        refs = StepRefs(self.env, sim, params, st, dvs, dds)
        return self.mode.low_level(refs, hs.active, action)

    def step_env(self, key, hs: HierState, action, params=None):
        """One step without auto-reset: (obs, hs', reward, terminated, truncated, info)."""
        params = self.default_params if params is None else params
        x, active, hinfo = self.low_level(hs, action, params)
        obs, sim, r, term, trunc, info = self.env.step_env(key, hs.sim, x, params)
        new = self._hier_state(sim, active, params)
        info = {**info, **hinfo, "active_options": active, "action_mask": new.mask}
        return obs, new, r, term, trunc, info

    def step(self, key, hs: HierState, action, params=None):
        """One step that resets where the episode ended (see Env.step)."""
        params = self.default_params if params is None else params
        k_step, k_reset = jax.random.split(key)
        obs, new, r, term, trunc, info = self.step_env(k_step, hs, action, params)
        obs_r, hs_r = self.reset(k_reset, params)
        done = term | trunc
        info = {
            **info,
            "final_obs": obs,
            "action_mask": jnp.where(done, hs_r.mask, info["action_mask"]),
        }
        new = select_tree(done, hs_r, new)
        return jnp.where(done, obs_r, obs), new, r, term, trunc, info


def sim_state(state):
    """The simulator state inside `state`: a HierState's `sim`, a SimState itself (what a
    `direct` mode's driver, the plain Env, carries)."""
    return state.sim if isinstance(state, HierState) else state


__all__ = ["MODES", "HierState", "HierarchicalEnv", "sim_state"]
