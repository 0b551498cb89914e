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
import numpy as np
from flax import struct

from optdrive.options import core
from optdrive.options.core import LATERAL, LONGITUDINAL, OptionParams, OptionStatus, status
from optdrive.options.modes import MODES, combined_pair, get_mode
from optdrive.options.policies import references
from optdrive.sim.env import Env, select_tree
from optdrive.sim.state import SimState

# NumPy, not jnp: importing this module must not start the JAX backend (the CLI sets the
# host device count before that)
_LONG = np.array(LONGITUDINAL, np.int32)
_LAT = np.array(LATERAL, np.int32)


@struct.dataclass
class HierState:
    """Simulator state plus the active options, the options' status in that state and the
    master choices open in it."""

    sim: SimState
    active: jnp.ndarray  # (2,) int32 option ids (longitudinal or single, lateral); -1: none
    status: OptionStatus  # of sim (cached: computed once per step)
    mask: jnp.ndarray  # (n_choices,) bool open master choices (see modes.MODES)


class HierarchicalEnv:
    """`Env` driven through one of the four master-action interfaces. Pure methods."""

    def __init__(self, env: Env, mode: str = "continuous", oparams: OptionParams | None = None):
        self.spec = get_mode(mode)
        self.env, self.mode = env, mode
        self.oparams = oparams or OptionParams()

    @property
    def default_params(self):
        return self.env.default_params

    def _status(self, sim: SimState, params) -> OptionStatus:
        """Status of the options this mode can choose (Safe of the others is not
        evaluated: they read unavailable; continuous mode uses none)."""
        return status(
            self.env.road, params, self.oparams, sim, self.env.config.d_max, self.spec.options
        )

    # ---- masks --------------------------------------------------------------------------
    def _direction_mask(self, st: OptionStatus, prev, choices):
        """(K,) open choices among option ids `choices` given the active id `prev`."""
        choices = jnp.asarray(choices)
        term = (prev < 0) | st.terminates[jnp.maximum(prev, 0)]
        hot = choices == prev
        return jnp.where(term, st.available[choices], hot), term

    def action_mask(self, hs: HierState) -> jnp.ndarray:
        """Open master choices in `hs` (n_choices,) bool: the state's cached `mask`."""
        return hs.mask

    def _mask(self, st: OptionStatus, active) -> jnp.ndarray:
        """Open master choices (n_choices,) bool given the status and the active ids."""
        pv, pd = active
        if self.mode == "options":
            return self._direction_mask(st, pv, jnp.arange(self.spec.n_choices))[0]
        if self.mode == "combined":
            mv = self._direction_mask(st, pv, _LONG)[0]
            md = self._direction_mask(st, pd, _LAT)[0]
            return (mv[:, None] & md[None, :]).reshape(-1)
        if self.mode == "hybrid":
            return self._direction_mask(st, pd, _LAT)[0]
        return jnp.ones(1, bool)

    # ---- API ----------------------------------------------------------------------------
    def reset(self, key, params=None):
        params = self.default_params if params is None else params
        obs, sim = self.env.reset(key, params)
        return obs, self._hier_state(sim, -jnp.ones(2, jnp.int32), params)

    def _hier_state(self, sim: SimState, active, params) -> HierState:
        st = self._status(sim, params)
        return HierState(sim, active, st, self._mask(st, active))

    def _choose(self, st, prev, choices, pick):
        """Chosen option id and whether the pick was overridden (one direction)."""
        choices = jnp.asarray(choices)
        mask, term = self._direction_mask(st, prev, choices)
        pick = jnp.clip(pick, 0, choices.shape[0] - 1)
        ok = mask[pick]
        chosen = jnp.where(ok, choices[pick], jnp.where(term, core.E, prev))
        reason = jnp.where(prev < 0, core.CONTINUES, st.reason[jnp.maximum(prev, 0)])
        reason = jnp.where(term & (prev >= 0), reason, core.CONTINUES)
        return chosen.astype(jnp.int32), ~ok, reason

    def low_level(self, hs: HierState, action, params):
        """Master action -> (normalised low-level action (2,), new active ids, info)."""
        env, sim, st = self.env, hs.sim, hs.status
        dvs, dds = references(env.road, params, self.oparams, sim, st, env.config.dt)
        pv, pd = hs.active
        none = jnp.zeros((), bool)
        if self.mode == "continuous":
            x = jnp.asarray(action, jnp.float32)
            return x, hs.active, {"option_overridden": none}
        if self.mode == "options":
            pick = jnp.asarray(action, jnp.int32)
            o, over, why = self._choose(st, pv, jnp.arange(self.spec.n_choices), pick)
            dv, dd, active, reasons = dvs[o], dds[o], jnp.stack([o, o]), jnp.stack([why, why])
        elif self.mode == "combined":
            a = jnp.asarray(action, jnp.int32)
            i_v, i_d = combined_pair(a)
            ov, over_v, why_v = self._choose(st, pv, _LONG, i_v)
            od, over_d, why_d = self._choose(st, pd, _LAT, i_d)
            dv, dd, over = dvs[ov], dds[od], over_v | over_d
            active, reasons = jnp.stack([ov, od]), jnp.stack([why_v, why_d])
        else:  # hybrid
            x_v, pick = action
            od, over, why_d = self._choose(st, pd, _LAT, jnp.asarray(pick, jnp.int32))
            dv = env.action_to_reference(
                sim, jnp.stack([jnp.asarray(x_v, jnp.float32), 0.0]), params
            )[0]
            dd = dds[od]
            active = jnp.stack([-jnp.ones((), jnp.int32), od])
            reasons = jnp.stack([jnp.zeros((), jnp.int32), why_d])
        x = env.reference_to_action(sim, dv, dd, params)
        info = {"option_overridden": over, "termination_reason": reasons}
        return x, active, info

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


__all__ = ["MODES", "HierState", "HierarchicalEnv"]
