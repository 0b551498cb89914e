"""The functional environment: `reset(key, params)` and `step(key, state, action, params)`.

The action is the ego's low-level action in normalised space, x in [-1, 1]^2, mapped by
sigma_pwl onto the state-dependent bounds: Delta-v = sigma_pwl(x0; dv bounds), Delta-d =
sigma_pwl(x1; dd bounds). Pure functions of pytrees: jit, vmap and scan them freely.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from optdrive.sim import collisions
from optdrive.sim.config import EnvParams, SimConfig, validate_params
from optdrive.sim.neighbours import lane_neighbours
from optdrive.sim.observation import obs_size, observe
from optdrive.sim.reward import reward, reward_components
from optdrive.sim.road import make_road
from optdrive.sim.safety import ego_bounds, sigma_pwl, sigma_pwl_inv
from optdrive.sim.scenarios import SCENARIO_FNS
from optdrive.sim.state import SimState
from optdrive.sim.traffic import traffic_actions
from optdrive.sim.vehicle import track


def select_tree(cond, on_true, on_false):
    """Pytree of leaves `on_true` where the scalar `cond` holds, else `on_false`."""
    return jax.tree_util.tree_map(lambda a, b: jnp.where(cond, a, b), on_true, on_false)


class Env:
    """Highway environment for one SimConfig. Methods are pure; jit them at the top."""

    def __init__(self, config: SimConfig | None = None, params: EnvParams | None = None):
        self.config = config or SimConfig()
        self.road = make_road(self.config)
        self._default_params = params or EnvParams()
        validate_params(self.config, self._default_params)

    @property
    def default_params(self) -> EnvParams:
        return self._default_params

    @property
    def obs_size(self) -> int:
        return obs_size(self.config)

    action_size = 2

    # ---- pieces -------------------------------------------------------------------------
    def with_bounds(self, state: SimState, params: EnvParams) -> SimState:
        """`state` with its cached ego bounds recomputed."""
        cfg = self.config
        b = ego_bounds(self.road, params, state, cfg.d_max, motion=(cfg.dt, cfg.substeps))
        return state.replace(bounds=jnp.stack(b).astype(jnp.float32))

    def observe(self, state: SimState, params: EnvParams) -> jnp.ndarray:
        """Observation (obs_size,) of `state` (uses its cached bounds)."""
        return observe(self.road, self.config, params, state, tuple(state.bounds))

    def action_to_reference(self, state: SimState, action, params: EnvParams):
        """Normalised action (2,) -> (Delta-v (m/s), Delta-d (m)) through sigma_pwl."""
        lo_v, hi_v, lo_d, hi_d = state.bounds
        dv = sigma_pwl(action[0], lo_v, hi_v, params.pwl_eps)
        dd = sigma_pwl(action[1], lo_d, hi_d, params.pwl_eps)
        return dv, dd

    def reference_to_action(self, state: SimState, dv, dd, params: EnvParams):
        """(Delta-v, Delta-d) -> the normalised action (2,) that sigma_pwl maps nearest to it."""
        lo_v, hi_v, lo_d, hi_d = state.bounds
        return jnp.stack(
            [
                sigma_pwl_inv(dv, lo_v, hi_v, params.pwl_eps),
                sigma_pwl_inv(dd, lo_d, hi_d, params.pwl_eps),
            ]
        )

    def emergency_action(self, state: SimState, params: EnvParams):
        """Normalised action of the emergency option: brake as far as the bounds allow, keep d."""
        return self.reference_to_action(state, -state.v[0], jnp.zeros(()), params)

    # ---- API ----------------------------------------------------------------------------
    def reset(self, key, params: EnvParams | None = None):
        """Draw an initial state. Returns (obs (obs_size,), state)."""
        params = self._default_params if params is None else params
        state = SCENARIO_FNS[self.config.scenario](key, self.road, self.config, params)
        state = self.with_bounds(state, params)
        return self.observe(state, params), state

    def step_env(self, key, state: SimState, action, params: EnvParams | None = None):
        """One MDP step without auto-reset: (obs, state, reward, terminated, truncated, info)."""
        del key  # traffic is deterministic; the key is kept for a uniform signature
        params = self._default_params if params is None else params
        cfg, road = self.config, self.road
        action = jnp.asarray(action, jnp.float32)
        invalid = ~jnp.all(jnp.isfinite(action))
        action = jnp.where(invalid, self.emergency_action(state, params), action)
        dv_e, dd_e = self.action_to_reference(state, action, params)

        nb = lane_neighbours(road, state, cfg.neighbours)
        dv, dd, tgt = traffic_actions(road, params, state, nb)
        is_ego = jnp.arange(state.n) == 0
        dv = jnp.where(is_ego, dv_e, dv)
        dd = jnp.where(is_ego, dd_e, dd)
        tgt = jnp.where(is_ego, road.lane_of(state.d[0] + dd_e), tgt)
        v_ref, d_ref = state.v + dv, state.d + dd

        kin = (state.s, state.d, state.gamma, state.v)
        s, d, g, v = track(road, params, kin, v_ref, d_ref, state.length, cfg.dt, cfg.substeps)
        valid = state.valid
        new = state.replace(
            s=jnp.where(valid, s, state.s),
            d=jnp.where(valid, d, state.d),
            gamma=jnp.where(valid, g, state.gamma),
            v=jnp.where(valid, v, state.v),
            target_lane=tgt,
            t=state.t + 1,
        )
        collided = collisions.ego_collision(road, new)
        # collision events of other vehicles: the step in which a vehicle starts to overlap
        hit = collisions.colliding(road, new, nb.lead_idx) & ~is_ego
        n_other = jnp.sum(hit & ~state.colliding, dtype=jnp.int32)
        new = new.replace(
            other_collisions=state.other_collisions + n_other,
            colliding=hit,
            ego_collided=collided,
        )
        new = self.with_bounds(new, params)
        comps = reward_components(road, params, new, cfg.d_max)
        r = reward(params, comps, collided)
        terminated = collided
        truncated = (new.t >= params.max_steps) & ~terminated
        info = {
            **comps,
            "invalid_action": invalid,
            "collision": collided,
            "other_collisions": n_other,
            "dv": dv_e,
            "dd": dd_e,
            "bounds": state.bounds,
        }
        return self.observe(new, params), new, r, terminated, truncated, info

    def step(self, key, state: SimState, action, params: EnvParams | None = None):
        """One MDP step that resets where the episode ended (for batched use).

        The returned obs and state are the reset ones where terminated | truncated;
        info["final_obs"] holds the observation the episode ended in.
        """
        params = self._default_params if params is None else params
        key_step, key_reset = jax.random.split(key)
        obs, new, r, term, trunc, info = self.step_env(key_step, state, action, params)
        obs_r, state_r = self.reset(key_reset, params)
        done = term | trunc
        info = {**info, "final_obs": obs}
        state = select_tree(done, state_r, new)
        obs = jnp.where(done, obs_r, obs)
        return obs, state, r, term, trunc, info

    def reset_batch(self, keys, params: EnvParams | None = None):
        """Reset a batch: keys (B, 2) -> (obs (B, obs_size), states with leading axis B)."""
        params = self._default_params if params is None else params
        return jax.vmap(self.reset, in_axes=(0, _params_axes(params)))(keys, params)

    def step_batch(self, keys, states: SimState, actions, params: EnvParams | None = None):
        """`step` over a batch (B,), resetting only on steps where some episode ended.

        Same results as vmapping `step`, but the resets run under one `lax.cond` on
        any(done), so the (rare) reset costs nothing on other steps. Under a further vmap
        (e.g. over seeds) the cond becomes a select and the saving is lost.
        `params` may be shared (scalar leaves) or batched (leading axis B).
        """
        params = self._default_params if params is None else params
        axes = _params_axes(params)
        ks = jax.vmap(jax.random.split)(keys)
        key_step, key_reset = ks[:, 0], ks[:, 1]
        step = jax.vmap(self.step_env, in_axes=(0, 0, 0, axes))
        obs, new, r, term, trunc, info = step(key_step, states, actions, params)
        done = term | trunc
        info = {**info, "final_obs": obs}

        def reset_done(operand):
            obs, new = operand
            obs_r, state_r = jax.vmap(self.reset, in_axes=(0, axes))(key_reset, params)

            def pick(a, b):
                return jnp.where(done.reshape(done.shape + (1,) * (a.ndim - 1)), a, b)

            return pick(obs_r, obs), jax.tree_util.tree_map(pick, state_r, new)

        obs, new = jax.lax.cond(jnp.any(done), reset_done, lambda o: o, (obs, new))
        return obs, new, r, term, trunc, info


def _params_axes(params: EnvParams):
    """vmap axes for params: None when every leaf is a scalar, else 0 (batched params)."""
    leaves = jax.tree_util.tree_leaves(params)
    return None if all(jnp.ndim(x) == 0 for x in leaves) else 0


def make(scenario: str | None = None, config: SimConfig | None = None, **config_fields) -> Env:
    """Build an Env. `make()` is the default; fields override SimConfig's defaults.

    Example: env = optdrive.make("overtaking", road="hwsim").
    """
    if config is None:
        config = SimConfig(scenario=scenario or "random", **config_fields)
    elif scenario is not None and scenario != config.scenario:
        raise ValueError(f"scenario={scenario!r}: differs from config.scenario={config.scenario!r}")
    elif config_fields:
        raise ValueError(
            f"config: pass either config or fields, not both ({sorted(config_fields)})"
        )
    return Env(config)
