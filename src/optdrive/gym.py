"""Gymnasium adapter: `HighwayEnv`, registered as "optdrive/Highway-v0".

One environment, NumPy in and out, for code written against the Gymnasium API. The
simulator underneath is the functional `optdrive.sim.Env`; its `reset` and `step_env` are
jitted once per SimConfig and shared by every HighwayEnv of that config (module cache).
The batched `optdrive.gym_vector.HighwayVectorEnv` (`gymnasium.make_vec`) is built from
the same pure pieces (`pieces`).

    env = gymnasium.make("optdrive/Highway-v0", scenario="overtaking", render_mode="rgb_array")
    obs, info = env.reset(seed=0)
    obs, reward, terminated, truncated, info = env.step(env.action_space.sample())

The action is the ego's normalised low-level action x in [-1, 1]^2 (Delta-v, Delta-d),
mapped onto the state-dependent safety bounds (0 = keep speed and offset).

Action validation (both Gymnasium envs): an action outside the action space raises
ValueError naming the offending value: a wrong shape or type, a non-finite number, a
continuous part outside [-1, 1], a discrete choice outside [0, n). The functional API
(`Env.step`) never raises inside jit: it maps a non-finite action to the emergency action
for safety and flags it in info["invalid_action"] (and clamps through sigma_pwl).
"""

from __future__ import annotations

from typing import Any, NamedTuple

import gymnasium
import jax
import jax.numpy as jnp
import numpy as np
from gymnasium import spaces

from optdrive.options.hierarchy import HierarchicalEnv, sim_state
from optdrive.options.modes import MODES, Mode, get_mode
from optdrive.runtime import cache_by
from optdrive.sim.config import EnvParams, SimConfig
from optdrive.sim.env import Env
from optdrive.sim.reward import ego_headway_gap, right_lane_open

__all__ = ["HighwayEnv", "MODES", "check_action", "pieces"]


def action_space(mode: Mode | str) -> spaces.Space:
    """Gymnasium's action space of `mode`, from its registry entry (options.modes):
    Box(-1, 1, (C,)) for the continuous parts, Discrete(n) for the choice, a Tuple of both
    where a mode has both (hybrid)."""
    m = get_mode(mode)
    box = spaces.Box(-1.0, 1.0, (m.cont_dim,), np.float32)
    if not m.discrete:
        return box
    if m.cont_dim == 0:
        return spaces.Discrete(m.n_choices)
    return spaces.Tuple((box, spaces.Discrete(m.n_choices)))


# (name, shape, dtype, lo, hi): where an output lies in a packed float32 vector
Layout = list[tuple[str, tuple[int, ...], np.dtype, int, int]]


class Pieces(NamedTuple):
    """The pure functions both Gymnasium envs jit, for one (SimConfig, mode).

    reset(key, params) -> (obs (obs_size,), state, info): info holds bounds (4,), speed
        (m/s), lane, t, offset (the ego's lateral offset d, m), gap (bumper gap to the
        leader overlapping the ego laterally, m; d_max if none: sim.reward.ego_headway_gap),
        right_open (the lane to the ego's right is open: sim.reward.right_lane_open) and,
        where the mode has options (not `direct`), action_mask (n,). offset, gap and
        right_open are what `optdrive.rollout.Trajectory` records of each step (d, gap,
        right_open), so a Gymnasium loop can build the same trace.
    outputs(key, state, pair, params) -> (state', out): one step without auto-reset, for
        the master action as its stored pair (a_cont (C,), a_disc ()) (`Mode.master`);
        the step's key is fold_in(episode key, t), so no key is carried back to Python
        (wrapping one costs more than the step's arithmetic). out holds obs, reward,
        terminated, truncated, the simulator's and hierarchy's info and the extras above.
    layout / reset_layout: where out / {"obs", **reset info} lie in a packed vector.
    """

    reset: Any
    outputs: Any
    layout: Layout
    reset_layout: Layout


def _layout_of(shapes: dict) -> Layout:
    layout, start = [], 0
    for k, v in shapes.items():
        if k == "final_obs":
            continue
        size = int(np.prod(v.shape, dtype=np.int64))
        layout.append((k, tuple(v.shape), np.dtype(v.dtype), start, start + size))
        start += size
    return layout


def pack(out: dict, layout: Layout) -> jnp.ndarray:
    """The entries of `out` named in `layout` as one float32 vector (layout's size,).

    Exact for bools and for integers below 2^24 (step counts, lanes, option ids), so one
    device-to-host transfer per step carries everything instead of ~30."""
    return jnp.concatenate([jnp.ravel(out[name]).astype(jnp.float32) for name, *_ in layout])


def pieces(env: Env, mode: Mode | str = "continuous") -> Pieces:
    """The pure reset/step functions of `mode` over `env` (cached per SimConfig and mode).
    Params are always passed explicitly, so the cached closure's defaults never matter."""
    return _pieces(env, get_mode(mode))


@cache_by(lambda env, mode: (env.config, mode))
def _pieces(env: Env, mode: Mode) -> Pieces:
    driver = env if mode.direct else HierarchicalEnv(env, mode)

    def extras(state, params):
        sim = sim_state(state)
        out = {"speed": sim.v[0], "lane": env.road.lane_of(sim.d[0]), "t": sim.t}
        out["offset"] = sim.d[0]
        out["gap"] = ego_headway_gap(env.road, sim, env.config.d_max)
        out["right_open"] = right_lane_open(env.road, params, sim)
        if not mode.direct:
            out["action_mask"] = driver.action_mask(state)
        return out

    def reset_fn(key, params):
        obs, state = driver.reset(key, params)
        return obs, state, {"bounds": sim_state(state).bounds, **extras(state, params)}

    def outputs(key, state, pair, params):
        sub = jax.random.fold_in(key, sim_state(state).t)
        obs, new, r, term, trunc, info = driver.step_env(sub, state, mode.master(*pair), params)
        out = {"obs": obs, "reward": r, "terminated": term, "truncated": trunc}
        return new, {**out, **info, **extras(new, params)}

    key0, p0 = jax.random.key(0), env.default_params
    pair0 = (jnp.zeros(mode.cont_dim, jnp.float32), jnp.zeros((), jnp.int32))
    obs0, state0, info0 = jax.eval_shape(reset_fn, key0, p0)
    shapes = jax.eval_shape(outputs, key0, state0, pair0, p0)[1]
    return Pieces(reset_fn, outputs, _layout_of(shapes), _layout_of({"obs": obs0, **info0}))


class Flat(NamedTuple):
    """Where each array of a pytree lies in one flat buffer per dtype.

    A jitted call costs ~0.6 us per argument array and ~2 us per result array on top of its
    arithmetic; the single env's state and params are 60-70 arrays, so they cross the jit
    boundary as 2-3 buffers (`flatten`) and are cut back into arrays inside (`unflatten`)."""

    treedef: Any
    dtypes: tuple  # the buffers' dtypes, in buffer order
    spec: tuple  # per leaf: (buffer index, start, size, shape)


def flat_of(tree) -> Flat:
    """The Flat of `tree`, a pytree of arrays or ShapeDtypeStructs."""
    leaves, treedef = jax.tree_util.tree_flatten(tree)
    dtypes = tuple(sorted({np.dtype(x.dtype) for x in leaves}, key=str))
    ends, spec = [0] * len(dtypes), []
    for x in leaves:
        g, size = dtypes.index(np.dtype(x.dtype)), int(np.prod(x.shape, dtype=np.int64))
        spec.append((g, ends[g], size, tuple(x.shape)))
        ends[g] += size
    return Flat(treedef, dtypes, tuple(spec))


def flatten(flat: Flat, tree) -> tuple:
    """`tree` (of `flat`'s structure and dtypes) as one 1-D buffer per dtype."""
    leaves = flat.treedef.flatten_up_to(tree)
    return tuple(
        jnp.concatenate(
            [jnp.ravel(x) for x, (g, *_) in zip(leaves, flat.spec, strict=True) if g == i]
        )
        for i in range(len(flat.dtypes))
    )


def unflatten(flat: Flat, buffers) -> Any:
    """The inverse of `flatten`."""
    leaves = [buffers[g][lo : lo + n].reshape(shape) for g, lo, n, shape in flat.spec]
    return flat.treedef.unflatten(leaves)


class Compiled(NamedTuple):
    """The single env's jitted functions for one (SimConfig, mode); see `_compiled`."""

    reset: Any
    step: Any
    state: Any
    params: Any
    layout: Layout
    params_flat: Flat


def _compiled(env: Env, mode: Mode) -> Compiled:
    """The single env's jitted functions, cached per SimConfig and mode.

    reset(key, params buffers) -> (obs, state buffers, info)
    step(key, state buffers, pair, params buffers) -> (state' buffers, packed (layout's
    size,) float32), for the master action as its stored pair (see `check_action`)
    state(state buffers) -> the state pytree; params(params) -> params buffers.
    State and params travel as one buffer per dtype (`Flat`): 2-3 arrays instead of 60-70
    (the state is 15-23 arrays, EnvParams 46), 45 us of a ~300 us step.
    """
    return _compiled_for(env, get_mode(mode))


@cache_by(lambda env, mode: (env.config, mode))
def _compiled_for(env: Env, mode: Mode) -> Compiled:
    pc = _pieces(env, mode)
    p_flat = flat_of(jax.tree_util.tree_map(jnp.asarray, env.default_params))
    state0 = jax.eval_shape(pc.reset, jax.random.key(0), env.default_params)[1]
    s_flat = flat_of(state0)

    def reset_fn(key, p_bufs):
        obs, state, info = pc.reset(key, unflatten(p_flat, p_bufs))
        return obs, flatten(s_flat, state), info

    def step_fn(key, s_bufs, pair, p_bufs):
        state, params = unflatten(s_flat, s_bufs), unflatten(p_flat, p_bufs)
        new, out = pc.outputs(key, state, pair, params)
        return flatten(s_flat, new), pack(out, pc.layout)

    return Compiled(
        jax.jit(reset_fn),
        # the state is donated: each step replaces it, so its buffers are reused in place
        jax.jit(step_fn, donate_argnums=1),
        jax.jit(lambda b: unflatten(s_flat, b)),
        jax.jit(lambda p: flatten(p_flat, p)),
        pc.layout,
        p_flat,
    )


def _unpack(packed: np.ndarray, layout: Layout) -> dict:
    """The host-side inverse of `pack`: name -> Python scalar or NumPy array.

    One `tolist()` turns every scalar at once (numpy's per-element `.item()` cost ~1 us
    each)."""
    values = packed.tolist()
    out = {}
    for name, shape, dtype, lo, hi in layout:
        if shape == ():
            out[name] = _PY_SCALAR[dtype.kind](values[lo])
        else:
            out[name] = packed[lo:hi].reshape(shape).astype(dtype)
    return out


_PY_SCALAR = {"b": bool, "i": int, "u": int, "f": float}


def unpack_batch(packed: np.ndarray, layout: Layout) -> dict:
    """`_unpack` over a batch: packed (B, size) -> name -> NumPy array (B, *shape).

    float32 entries are views into `packed` (no copy; the caller hands out a fresh packed
    array every step), the others converted copies."""
    b = packed.shape[0]
    return {
        name: packed[:, lo:hi].reshape((b, *shape)).astype(dtype, copy=False)
        for name, shape, dtype, lo, hi in layout
    }


def _to_host_info(info: dict) -> dict:
    """Info of device arrays -> Python scalars (0-d) and NumPy arrays (the rest)."""
    out = {}
    for k, v in info.items():
        a = np.asarray(v)
        out[k] = a.item() if a.ndim == 0 else a
    return out


# ---- action validation (shared by HighwayEnv and HighwayVectorEnv) ---------------------------
def check_action(mode: Mode | str, action, batch: int | None = None):
    """Validate one Gymnasium action (batch None) or a batch of `batch` actions.

    Returns the action as its stored pair of NumPy arrays (a_cont float32 (C,), a_disc
    int32 ()), leading axis B for a batch, which the jitted steps turn into the mode's
    master action (`Mode.master`): continuous (x (2,), 0), options / combined ((0,), a),
    hybrid (x_v (1,), i_d). Raises ValueError naming the offending value (and env index)
    for anything outside the action space: wrong shape or type, non-finite, continuous
    part outside [-1, 1], discrete choice outside [0, n).
    """
    m = get_mode(mode)
    lead = () if batch is None else (batch,)
    c, n = (m.cont_dim,), m.n_choices
    if not m.discrete:
        x = _check_box(action, lead + c, f"action {m.cont_label}")
        return x, np.zeros(lead, np.int32)
    if m.cont_dim == 0:
        return np.zeros(lead + c, np.float32), _check_choice(action, lead, n, "action")
    if not isinstance(action, tuple | list) or len(action) != 2:
        raise ValueError(
            f"action={action!r}: expected ({m.cont_label} array {lead + c} in [-1, 1], "
            f"{m.choice_label} int{' array ' + str(lead) if lead else ''} in [0, {n}))"
        )
    x = _check_box(action[0], lead + c, f"action[0] ({m.cont_label})")
    return x, _check_choice(action[1], lead, n, f"action[1] ({m.choice_label})")


def _where(bad: np.ndarray, lead: tuple) -> tuple[str, Any]:
    """(' of env i' or '', index of the first offending env / action) for an error."""
    if not lead:
        return "", ()
    i = int(np.argmax(bad.reshape(lead[0], -1).any(-1)))
    return f" of env {i}", i


def _check_choice(action, lead: tuple, n: int, what: str) -> np.ndarray:
    try:
        a = np.asarray(action)
    except (TypeError, ValueError) as e:
        raise ValueError(f"{what}={action!r}: not an integer choice ({e})") from e
    if a.shape != lead or not np.issubdtype(a.dtype, np.integer):
        kind = f"integers of shape {lead}" if lead else "an integer"
        raise ValueError(f"{what}={action!r}: must be {kind} in [0, {n})")
    bad = (a < 0) | (a >= n)
    if bad.any():
        env, i = _where(bad, lead)
        raise ValueError(f"{what}{env}={a[i]!r}: must be an integer in [0, {n})")
    return a.astype(np.int32)


def _check_box(action, shape: tuple, what: str) -> np.ndarray:
    try:
        a = np.asarray(action, dtype=np.float32)
    except (TypeError, ValueError) as e:
        raise ValueError(f"{what}={action!r}: not convertible to a float32 array ({e})") from e
    if a.shape != shape:
        raise ValueError(f"{what}: expected shape {shape}, got shape {a.shape}: {action!r}")
    inside = np.abs(a) <= 1.0  # False for NaN too: one pass in the common case
    if not inside.all():
        lead = shape[:-1]
        finite = np.isfinite(a)
        env, i = _where(~finite if not finite.all() else ~inside, lead)
        row = a[i].tolist()
        if not finite.all():
            raise ValueError(f"{what}{env}: must be finite, got {row}")
        raise ValueError(f"{what}{env}={row}: outside the action space [-1, 1]")
    return a


def render_sim(env: Env, sim, params, size, width_m: float, reward: float | None):
    """rgb_array frame (H, W, 3) uint8 of one SimState `sim` (see viz.render.render_frame)."""
    from optdrive.viz.render import render_frame

    info = None if reward is None else {"reward": reward}
    return render_frame(env, sim, params, width_m=width_m, size=size, info=info)


def make_sim(scenario: str, config: SimConfig | None, params, config_fields: dict) -> Env:
    """The functional Env of a Gymnasium adapter's arguments: a full `config` (then
    `scenario` is left at "random" or matches it, and no config fields are passed) or a
    SimConfig of `scenario` and `config_fields`; `params` validated against it."""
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


class HighwayAdapter:
    """What both Gymnasium adapters share: the constructor's checks and the functional Env
    underneath (`_init_sim`), its properties, the single env's spaces and rendering."""

    metadata: dict[str, Any] = {"render_modes": ["rgb_array"], "render_fps": 10}

    render_size: tuple[int, int] = (640, 320)
    """(width, height) in pixels of the rgb_array frames."""
    render_width_m: float = 120.0
    """Width (m) of road shown in a frame."""

    mode: Mode
    _env: Env
    _params: EnvParams

    def _init_sim(self, render_mode, mode, scenario, config, params, config_fields) -> None:
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(
                f"render_mode={render_mode!r}: must be None or one of "
                f"{self.metadata['render_modes']}"
            )
        self.render_mode = render_mode
        self.mode = get_mode(mode)
        self._env = make_sim(scenario, config, params, config_fields)
        dt = self._env.config.dt
        if abs(1.0 / dt - self.metadata["render_fps"]) > 1e-6:
            self.metadata = {**self.metadata, "render_fps": 1.0 / dt}
        n = self._env.obs_size
        self._single_spaces = (
            spaces.Box(-np.inf, np.inf, (n,), np.float32),
            action_space(self.mode),
        )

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

    def _render(self, state, reward: float | None, started: bool):
        """The rgb_array frame of `state` (a SimState or HierState), None (with a warning)
        without a render mode."""
        name = type(self).__name__
        if self.render_mode is None:
            gymnasium.logger.warn(
                f"{name}.render: no render_mode was set; pass render_mode='rgb_array'"
            )
            return None
        if not started:
            raise RuntimeError(f"{name}.render: call reset() before render()")
        return render_sim(
            self._env, sim_state(state), self._params, self.render_size, self.render_width_m, reward
        )


class HighwayEnv(HighwayAdapter, gymnasium.Env):
    """The optdrive highway as a Gymnasium environment (single, NumPy, float32 obs).

    Args:
        render_mode: None or "rgb_array" (an (H, W, 3) uint8 bird's-eye frame on the ego).
        mode: the way to drive: a registered `Mode` or its name (options.modes.MODES).
        scenario: initial-state distribution ("random", "overtaking", "cut_in"), used when
            `config` is not given.
        config: a full SimConfig (then `scenario` must be left at its default or match it,
            and no config fields may be passed).
        params: EnvParams (traced into the jitted step; defaults: EnvParams()).
        **config_fields: SimConfig fields, e.g. n_vehicles=30, road="hwsim".

    Observation: (obs_size,) float32, normalised to about [-1, 1] but not bounded, so the
    space is Box(-inf, inf). Action: Box(-1, 1, (2,), float32) (other modes: action_space(mode));
    anything outside the space raises ValueError (`check_action`). Reward: float in [-1, 1].
    terminated: the ego collided; truncated: params.max_steps steps were taken.
    Info: the simulator's info (penalties p_f, p_v, p_c, p_r, collision, dv, dd, bounds, ...)
    plus speed, lane, t, offset (m), gap (m) and right_open (`pieces`), as Python scalars
    and NumPy arrays.
    """

    def __init__(
        self,
        render_mode: str | None = None,
        mode: Mode | str = "continuous",
        scenario: str = "random",
        config: SimConfig | None = None,
        params: EnvParams | None = None,
        **config_fields,
    ):
        self._init_sim(render_mode, mode, scenario, config, params, config_fields)
        self._fns = _compiled(self._env, self.mode)
        self._layout = self._fns.layout
        self._set_params(self._env.default_params)
        self.observation_space, self.action_space = self._single_spaces
        self._mask = None
        self._leaves = None  # the state's buffers (see _compiled)
        self._key = None
        self._last_reward: float | None = None

    @property
    def state(self):
        """The current state (device arrays; a HierState outside the continuous mode), None
        before the first reset. A copy cut from the env's state buffers: the next step
        does not change it."""
        return None if self._leaves is None else self._fns.state(self._leaves)

    def _set_params(self, params: EnvParams) -> None:
        # packed once into device buffers: no per-step conversion of ~45 Python scalars.
        # Each leaf takes the dtype the step was compiled for; an integer or boolean field
        # whose value that dtype cannot hold is an error, not a silent rounding.
        flat = self._fns.params_flat
        cast = []
        leaves = jax.tree_util.tree_leaves_with_path(params)
        for (path, x), (g, _, _, shape) in zip(leaves, flat.spec, strict=True):
            a, dtype = np.asarray(x), flat.dtypes[g]
            c = a.astype(dtype)
            exact = dtype.kind == "f" and a.dtype.kind in "biuf" or np.array_equal(c, a)
            if c.shape != shape or not exact:
                raise ValueError(
                    f"params{jax.tree_util.keystr(path)}={x!r}: must be {dtype} of shape {shape}"
                )
            cast.append(c)
        self._params = jax.device_put(params)
        self._p_leaves = self._fns.params(flat.treedef.unflatten(cast))

    # ---- API ------------------------------------------------------------------------------
    def reset(self, *, seed: int | None = None, options: dict | None = None):
        """Start an episode. Same seed -> same episode (Gymnasium's np_random conventions).

        options: {"params": EnvParams} replaces the parameters from this episode on.
        """
        super().reset(seed=seed)
        if options and "params" in options:
            Env(self._env.config, options["params"])  # validates; raises ValueError
            self._set_params(options["params"])
        words = self.np_random.integers(0, 2**32, size=(2, 2), dtype=np.uint32)
        k_reset = jax.random.wrap_key_data(jnp.asarray(words[0]), impl="threefry2x32")
        self._key = jax.random.wrap_key_data(jnp.asarray(words[1]), impl="threefry2x32")
        obs, self._leaves, info = self._fns.reset(k_reset, self._p_leaves)
        self._last_reward = None
        obs, info = jax.device_get((obs, info))
        info = _to_host_info(info)
        self._mask = info.get("action_mask")
        return np.asarray(obs, np.float32), info

    def step(self, action):
        if self._leaves is None:
            raise RuntimeError("HighwayEnv.step: call reset() before step()")
        a = check_action(self.mode, action)
        self._leaves, packed = self._fns.step(self._key, self._leaves, a, self._p_leaves)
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
        if self._leaves is None:
            raise RuntimeError("HighwayEnv.action_masks: call reset() first")
        if self._mask is None:
            return np.ones(1, bool)
        return np.asarray(self._mask, bool)

    def render(self):
        state = self.state
        return self._render(state, self._last_reward, state is not None)

    def close(self):
        self._leaves = None
        self._key = None
