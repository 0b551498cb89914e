"""Gymnasium adapter: `HighwayEnv`, registered as "optdrive/Highway-v0".

One environment, NumPy in and out, for code written against the Gymnasium API. The
simulator underneath is the functional `optdrive.sim.Env`; its `reset` and `step_env` are
jitted once per SimConfig and shared by every HighwayEnv of that config (module cache).

    env = gymnasium.make("optdrive/Highway-v0", scenario="overtaking", render_mode="rgb_array")
    obs, info = env.reset(seed=0)
    obs, reward, terminated, truncated, info = env.step(env.action_space.sample())

The action is the ego's normalised low-level action x in [-1, 1]^2 (Delta-v, Delta-d),
mapped onto the state-dependent safety bounds (0 = keep speed and offset).
"""

from __future__ import annotations

import threading
from typing import Any

import gymnasium
import jax
import jax.numpy as jnp
import numpy as np
from gymnasium import spaces

from optdrive.options.hierarchy import MODES
from optdrive.sim.config import EnvParams, SimConfig
from optdrive.sim.env import Env

__all__ = ["HighwayEnv", "MODES"]

ACTION_SPACES = {
    "continuous": lambda: spaces.Box(-1.0, 1.0, (2,), np.float32),
    "options": lambda: spaces.Discrete(6),
    "combined": lambda: spaces.Discrete(16),
    "hybrid": lambda: spaces.Tuple((spaces.Box(-1.0, 1.0, (1,), np.float32), spaces.Discrete(4))),
}

_COMPILED: dict[tuple[SimConfig, str], tuple[Any, Any, Any]] = {}
_COMPILED_LOCK = threading.Lock()


def _compiled(env: Env, mode: str = "continuous"):
    """(reset_fn, step_fn, layout) jitted for env.config, cached at module level.

    reset_fn(key, params) -> (obs, state, info)
    step_fn(key, state, action, params) -> (state', packed); the step's key is
    fold_in(episode key, t), so no key is carried back to Python (wrapping one costs more
    than the step's arithmetic).
    packed is one float32 vector holding obs, reward, terminated, truncated and the info
    entries (`layout` says where): one device-to-host transfer per step instead of ~30.
    Params are always passed explicitly, so the cached closure's defaults never matter.
    """
    with _COMPILED_LOCK:
        fns = _COMPILED.get((env.config, mode))
        if fns is not None:
            return fns
        if mode == "continuous":
            driver, sim_of, action0 = env, (lambda s: s), jnp.zeros(2)
        else:
            from optdrive.options.hierarchy import HierarchicalEnv

            driver = HierarchicalEnv(env, mode)
            sim_of = lambda s: s.sim  # noqa: E731
            action0 = (jnp.zeros(()), jnp.zeros((), jnp.int32)) if mode == "hybrid" else 0

        def extras(state):
            sim = sim_of(state)
            out = {"speed": sim.v[0], "lane": env.road.lane_of(sim.d[0]), "t": sim.t}
            if mode != "continuous":
                out["action_mask"] = driver.action_mask(state)
            return out

        def reset_fn(key, params):
            obs, state = driver.reset(key, params)
            return obs, state, {"bounds": sim_of(state).bounds, **extras(state)}

        def outputs(key, state, action, params):
            sub = jax.random.fold_in(key, sim_of(state).t)
            obs, new, r, term, trunc, info = driver.step_env(sub, state, action, params)
            out = {"obs": obs, "reward": r, "terminated": term, "truncated": trunc}
            return key, new, {**out, **info, **extras(new)}

        def step_fn(key, state, action, params):
            _, new, out = outputs(key, state, action, params)
            flat = [jnp.ravel(out[entry[0]]).astype(jnp.float32) for entry in layout]
            return new, jnp.concatenate(flat)

        _, state0 = jax.eval_shape(driver.reset, jax.random.key(0), env.default_params)
        shapes = jax.eval_shape(outputs, jax.random.key(0), state0, action0, env.default_params)[2]
        layout, start = [], 0
        for k, v in shapes.items():
            if k == "final_obs":
                continue
            size = int(np.prod(v.shape, dtype=np.int64))
            layout.append((k, v.shape, np.dtype(v.dtype), start, start + size))
            start += size
        # the state is donated: each step replaces it, so its buffers are reused in place
        fns = (jax.jit(reset_fn), jax.jit(step_fn, donate_argnums=1), layout)
        _COMPILED[(env.config, mode)] = fns
        return fns


def _unpack(packed: np.ndarray, layout) -> dict:
    """The host-side inverse of step_fn's packing: name -> Python scalar or NumPy array."""
    out = {}
    for name, shape, dtype, lo, hi in layout:
        if shape == ():
            out[name] = dtype.type(packed[lo]).item()
        else:
            out[name] = packed[lo:hi].reshape(shape).astype(dtype)
    return out


def _to_host_info(info: dict) -> dict:
    """Info of device arrays -> Python scalars (0-d) and NumPy arrays (the rest)."""
    out = {}
    for k, v in info.items():
        a = np.asarray(v)
        out[k] = a.item() if a.ndim == 0 else a
    return out


class HighwayEnv(gymnasium.Env):
    """The optdrive highway as a Gymnasium environment (single, NumPy, float32 obs).

    Args:
        render_mode: None or "rgb_array" (an (H, W, 3) uint8 bird's-eye frame on the ego).
        scenario: initial-state distribution ("random", "overtaking", "cut_in"), used when
            `config` is not given.
        config: a full SimConfig (then `scenario` must be left at its default or match it,
            and no config fields may be passed).
        params: EnvParams (traced into the jitted step; defaults: EnvParams()).
        **config_fields: SimConfig fields, e.g. n_vehicles=30, road="hwsim".

    Observation: (obs_size,) float32, normalised to about [-1, 1] but not bounded, so the
    space is Box(-inf, inf). Action: Box(-1, 1, (2,), float32). Reward: float in [-1, 1].
    terminated: the ego collided; truncated: params.max_steps steps were taken.
    Info: the simulator's info (penalties p_f, p_v, p_c, p_r, collision, dv, dd, bounds, ...)
    plus speed, lane and t, as Python scalars and NumPy arrays.
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 10}

    render_size: tuple[int, int] = (640, 320)
    """(width, height) in pixels of the rgb_array frames."""
    render_width_m: float = 120.0
    """Width (m) of road shown in a frame."""

    def __init__(
        self,
        render_mode: str | None = None,
        mode: str = "continuous",
        scenario: str = "random",
        config: SimConfig | None = None,
        params: EnvParams | None = None,
        **config_fields,
    ):
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(
                f"render_mode={render_mode!r}: must be None or one of "
                f"{self.metadata['render_modes']}"
            )
        if mode not in MODES:
            raise ValueError(f"mode={mode!r}: must be one of {MODES}")
        self.render_mode = render_mode
        self.mode = mode
        self._env = self._make_sim(scenario, config, params, config_fields)
        self._reset_fn, self._step_fn, self._layout = _compiled(self._env, mode)
        # params as device arrays once: no per-step conversion of ~60 Python scalars
        self._params = jax.device_put(self._env.default_params)
        dt = self._env.config.dt
        if abs(1.0 / dt - self.metadata["render_fps"]) > 1e-6:
            self.metadata = {**self.metadata, "render_fps": 1.0 / dt}

        n = self._env.obs_size
        self.observation_space = spaces.Box(-np.inf, np.inf, (n,), np.float32)
        self.action_space = ACTION_SPACES[mode]()
        self._mask = None
        self._state = None
        self._key = None
        self._last_reward: float | None = None

    @staticmethod
    def _make_sim(scenario, config, params, config_fields) -> Env:
        """The functional Env (kept separate so later keywords can extend the constructor)."""
        if config is not None:
            if config_fields:
                raise ValueError(
                    f"config: pass either config or SimConfig fields, not both "
                    f"({sorted(config_fields)})"
                )
            if scenario not in ("random", config.scenario):
                raise ValueError(
                    f"scenario={scenario!r}: differs from config.scenario={config.scenario!r}; "
                    "set it in the config"
                )
        else:
            config = SimConfig(scenario=scenario, **config_fields)
        return Env(config, params)

    # ---- properties -----------------------------------------------------------------------
    @property
    def sim(self) -> Env:
        """The functional environment underneath."""
        return self._env

    @property
    def config(self) -> SimConfig:
        return self._env.config

    @property
    def params(self) -> EnvParams:
        return self._params

    @property
    def state(self):
        """The current state (device arrays; a HierState outside the continuous mode), None
        before the first reset. It is donated to the next step: do not keep it across steps."""
        return self._state

    # ---- API ------------------------------------------------------------------------------
    def reset(self, *, seed: int | None = None, options: dict | None = None):
        """Start an episode. Same seed -> same episode (Gymnasium's np_random conventions).

        options: {"params": EnvParams} replaces the parameters from this episode on.
        """
        super().reset(seed=seed)
        if options and "params" in options:
            Env(self._env.config, options["params"])  # validates; raises ValueError
            self._params = jax.device_put(options["params"])
        words = self.np_random.integers(0, 2**32, size=(2, 2), dtype=np.uint32)
        k_reset = jax.random.wrap_key_data(jnp.asarray(words[0]), impl="threefry2x32")
        self._key = jax.random.wrap_key_data(jnp.asarray(words[1]), impl="threefry2x32")
        obs, self._state, info = self._reset_fn(k_reset, self._params)
        self._last_reward = None
        obs, info = jax.device_get((obs, info))
        info = _to_host_info(info)
        self._mask = info.get("action_mask")
        return np.asarray(obs, np.float32), info

    def step(self, action):
        if self._state is None:
            raise RuntimeError("HighwayEnv.step: call reset() before step()")
        a = self._check_action(action)
        self._state, packed = self._step_fn(self._key, self._state, a, self._params)
        info = _unpack(np.asarray(packed), self._layout)
        self._mask = info.get("action_mask")
        obs = np.asarray(info.pop("obs"), np.float32)
        self._last_reward = float(info.pop("reward"))
        term, trunc = bool(info.pop("terminated")), bool(info.pop("truncated"))
        return obs, self._last_reward, term, trunc, info

    def action_masks(self) -> np.ndarray:
        """Open choices of the master policy now (bool; for maskable agents).

        options (6,), combined (16,), hybrid (4,) lateral options; continuous: (1,) True.
        """
        if self._state is None:
            raise RuntimeError("HighwayEnv.action_masks: call reset() first")
        if self._mask is None:
            return np.ones(1, bool)
        return np.asarray(self._mask, bool)

    def _check_action(self, action):
        if self.mode in ("options", "combined"):
            n = self.action_space.n
            try:
                a = np.asarray(action)
            except (TypeError, ValueError) as e:
                raise ValueError(f"action={action!r}: not an integer choice ({e})") from e
            if a.shape != () or not np.issubdtype(a.dtype, np.integer) or not 0 <= int(a) < n:
                raise ValueError(f"action={action!r}: must be an integer in [0, {n}) ({self.mode})")
            return np.int32(a)
        if self.mode == "hybrid":
            if not isinstance(action, tuple | list) or len(action) != 2:
                raise ValueError(
                    f"action={action!r}: expected (dv array (1,), lateral int in [0, 4))"
                )
            x = self._check_box(action[0], (1,), "action[0] (normalised Delta-v)")
            o = np.asarray(action[1])
            if o.shape != () or not np.issubdtype(o.dtype, np.integer) or not 0 <= int(o) < 4:
                raise ValueError(f"action[1]={action[1]!r}: must be an integer in [0, 4)")
            return (np.float32(x[0]), np.int32(o))
        return self._check_box(action, (2,), "action (Delta-v, Delta-d in [-1, 1])")

    @staticmethod
    def _check_box(action, shape, what) -> np.ndarray:
        try:
            a = np.asarray(action, dtype=np.float32)
        except (TypeError, ValueError) as e:
            raise ValueError(f"action={action!r}: not convertible to a float32 array ({e})") from e
        if a.shape != shape:
            raise ValueError(f"{what}: expected shape {shape}, got shape {a.shape}: {action!r}")
        if not np.all(np.isfinite(a)):
            raise ValueError(f"action: must be finite, got {a.tolist()} (shape {a.shape})")
        return a

    def render(self):
        if self.render_mode is None:
            gymnasium.logger.warn(
                "HighwayEnv.render: no render_mode was set; pass render_mode='rgb_array'"
            )
            return None
        if self._state is None:
            raise RuntimeError("HighwayEnv.render: call reset() before render()")
        from optdrive.viz.render import render_frame

        info = None if self._last_reward is None else {"reward": self._last_reward}
        sim = self._state if self.mode == "continuous" else self._state.sim
        return render_frame(
            self._env,
            sim,
            self._params,
            width_m=self.render_width_m,
            size=self.render_size,
            info=info,
        )

    def close(self):
        self._state = None
        self._key = None
