"""Batched Gymnasium adapter: `HighwayVectorEnv`, the vector entry point of
"optdrive/Highway-v0".

B environments stepped in ONE jitted call (the single env's pure step, `gym.pieces`,
vmapped), NumPy in and out, one device-to-host transfer per step:

    venv = gymnasium.make_vec("optdrive/Highway-v0", num_envs=64,
                              vectorization_mode="vector_entry_point", mode="combined")
    obs, info = venv.reset(seed=0)                  # obs (64, obs_size) float32
    masks = venv.action_masks()                     # (64, 16) bool
    obs, rewards, terminated, truncated, info = venv.step(actions)

Autoreset: Gymnasium's AutoresetMode.SAME_STEP (metadata["autoreset_mode"]). Where an
episode ends, step returns the first observation of the next episode; info["final_obs"]
(object array, None elsewhere) holds the observation it ended in and info["final_info"] its
step's info, both with masks `_final_obs` / `_final_info`; that env's other info entries
are its reset info (bounds, speed, lane, t, offset, gap, right_open, action_mask), and
the step-only entries are
masked off (`_key` False, value 0): the layout SyncVectorEnv builds in SAME_STEP mode.

Seeding follows SyncVectorEnv: reset(seed=s) seeds env i with s + i, reset(seed=[s0, ...])
env i with s_i, and env i then draws exactly the keys a `HighwayEnv` seeded alike draws, in
episode after episode (its next episode's keys are drawn on the host when one starts, and
wait on the device for the step that ends it). So env i of the vector env is the single env
with the same seed, step by step. reset(options={"reset_keys": keys}) starts env i's
episode from the JAX key keys[i] instead ((B, 2) uint32 key data, e.g. the keys
`optdrive.rollout.reset_keys` says a compiled rollout starts from): the same initial
states as `rollouts` on those keys (traffic is deterministic, so the same episodes under
the same actions). Invalid actions raise ValueError naming the env (`gym.check_action`).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
from gymnasium.utils import seeding
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space
from jax.sharding import Mesh, NamedSharding, PartitionSpec

from optdrive.gym import HighwayAdapter, check_action, pack, pieces
from optdrive.gym import unpack_batch as _unpack_batch
from optdrive.options.modes import Mode
from optdrive.runtime import cache_by
from optdrive.sim.config import EnvParams, SimConfig
from optdrive.sim.env import Env

__all__ = ["HighwayVectorEnv"]


def _wrap(words):
    """Key from its uint32 words (2,): the single env wraps its keys the same way."""
    return jax.random.wrap_key_data(words, impl="threefry2x32")


@cache_by(lambda env, mode, mesh: (env.config, mode, tuple(d.id for d in mesh.devices.flat)))
def _compiled(env: Env, mode: Mode, mesh: Mesh):
    """(reset_fn, step_fn) of B envs, jitted over `mesh` (batch split over its devices).

    reset_fn(words (B, 2, 2) uint32, params) -> (episode words (B, 2), states, packed
        (B, reset size)): words[:, 0] is the reset key, words[:, 1] the episode's key.
    step_fn(episode words (B, 2), states, pairs, params, pending (B, 2, 2)) ->
        (episode words', states', packed (B, step size + reset size)). Envs whose episode
        ended are reset with their pending words, under one lax.cond on any(done) (a reset
        costs several steps and is rare); their reset outputs fill the packed tail (zeros
        elsewhere). States and episode words are donated. pairs: the master actions as
        stored pairs (a_cont (B, C), a_disc (B,)) (`gym.check_action`).
    """
    pc = pieces(env, mode)
    reset_size = pc.reset_layout[-1][-1]

    def reset_one(words, params):
        obs, state, info = pc.reset(_wrap(words[0]), params)
        return state, pack({"obs": obs, **info}, pc.reset_layout)

    def reset_fn(words, params):
        states, packed = jax.vmap(reset_one, in_axes=(0, None))(words, params)
        return words[:, 1], states, packed

    def step_one(ep, state, action, params):
        new, out = pc.outputs(_wrap(ep), state, action, params)
        return new, pack(out, pc.layout), out["terminated"] | out["truncated"]

    def step_fn(ep, states, actions, params, pending):
        step = jax.vmap(step_one, in_axes=(0, 0, 0, None))
        new, packed, done = step(ep, states, actions, params)

        def with_resets(operand):
            ep, new = operand
            ep_r, states_r, packed_r = reset_fn(pending, params)

            def pick(a, b):
                return jnp.where(done.reshape(done.shape + (1,) * (a.ndim - 1)), a, b)

            tail = jnp.where(done[:, None], packed_r, 0.0)
            return pick(ep_r, ep), jax.tree_util.tree_map(pick, states_r, new), tail

        def without(operand):
            ep, new = operand
            return ep, new, jnp.zeros((done.shape[0], reset_size), jnp.float32)

        ep, new, tail = jax.lax.cond(jnp.any(done), with_resets, without, (ep, new))
        return ep, new, jnp.concatenate([packed, tail], axis=1)

    # each device runs its share of the batch on its own (shard_map), so the reset
    # cond is taken per shard: no cross-device reduction of `done` in the step.
    # check_vma=False: every value inside is per shard, and the cond's no-reset branch
    # (constant zeros) would otherwise need a pcast to match the reset branch's type
    env_axis, shared = PartitionSpec("env"), PartitionSpec()
    on_env, on_all = NamedSharding(mesh, env_axis), NamedSharding(mesh, shared)
    step_specs = (env_axis, env_axis, env_axis, shared, env_axis)
    fns = (
        jax.jit(
            jax.shard_map(
                reset_fn,
                mesh=mesh,
                in_specs=(env_axis, shared),
                out_specs=env_axis,
                check_vma=False,
            ),
            in_shardings=(on_env, on_all),
            out_shardings=on_env,
        ),
        jax.jit(
            jax.shard_map(
                step_fn, mesh=mesh, in_specs=step_specs, out_specs=env_axis, check_vma=False
            ),
            in_shardings=(on_env, on_env, on_env, on_all, on_env),
            out_shardings=on_env,
            donate_argnums=(0, 1),
        ),
    )
    return fns


class HighwayVectorEnv(HighwayAdapter, VectorEnv):
    """`num_envs` optdrive highways as one Gymnasium vector env (NumPy, float32 obs).

    Args:
        num_envs: B, the number of environments.
        render_mode: None or "rgb_array": render() returns the (H, W, 3) uint8 frame of env
            `render_env` (an attribute: set it to watch another env).
        mode, scenario, config, params, **config_fields: as for `HighwayEnv` (all B envs
            share the SimConfig and EnvParams).
        devices: how many local devices to split the batch over (the largest count <= it
            that divides B; None: all, e.g. one per CPU core under `optdrive bench`).

    Spaces: single_observation_space Box(-inf, inf, (obs_size,)), single_action_space as
    `HighwayEnv`; observation_space / action_space are their batches (Gymnasium's
    batch_space: (B, ...) Boxes, MultiDiscrete for Discrete, a Tuple of both for hybrid).
    step returns obs (B, obs_size) float32, rewards (B,) float64, terminated / truncated
    (B,) bool and infos in Gymnasium's vector convention (key -> (B, ...) array, `_key` ->
    (B,) bool mask). Seeding and autoreset: see the module docstring.
    """

    metadata = {
        "render_modes": ["rgb_array"],
        "render_fps": 10,
        "autoreset_mode": AutoresetMode.SAME_STEP,
    }

    def __init__(
        self,
        num_envs: int = 1,
        render_mode: str | None = None,
        mode: Mode | str = "continuous",
        scenario: str = "random",
        config: SimConfig | None = None,
        params: EnvParams | None = None,
        render_env: int = 0,
        devices: int | None = None,
        **config_fields,
    ):
        if isinstance(num_envs, bool) or not isinstance(num_envs, int | np.integer) or num_envs < 1:
            raise ValueError(f"num_envs={num_envs!r}: must be an integer >= 1")
        self._init_sim(render_mode, mode, scenario, config, params, config_fields)
        self.num_envs = int(num_envs)
        self.render_env = render_env
        avail = jax.local_devices()
        n_dev = min(len(avail) if devices is None else max(int(devices), 1), len(avail))
        while self.num_envs % n_dev:
            n_dev -= 1
        self._mesh = Mesh(np.array(avail[:n_dev]), ("env",))
        self._params = self._put_params(self._env.default_params)
        self._reset_fn, self._step_fn = _compiled(self._env, self.mode, self._mesh)
        pc = pieces(self._env, self.mode)
        self._layout, self._reset_layout = pc.layout, pc.reset_layout
        self._step_size = pc.layout[-1][-1]
        self._reset_keys = tuple(name for name, *_ in pc.reset_layout if name != "obs")
        self._batch_sharding = NamedSharding(self._mesh, PartitionSpec("env"))
        self.single_observation_space, self.single_action_space = self._single_spaces
        self.observation_space = batch_space(self.single_observation_space, self.num_envs)
        self.action_space = batch_space(self.single_action_space, self.num_envs)
        self._rngs: list[np.random.Generator | None] = [None] * self.num_envs
        self._pending = np.zeros((self.num_envs, 2, 2), np.uint32)  # next episode's words
        self._pending_dev = None
        self._state = self._ep = self._mask = self._last_rewards = None

    def _put_params(self, params: EnvParams) -> EnvParams:
        # replicated on the mesh once, as the step's in_shardings want them: left on one
        # device, all ~46 leaves were re-sharded on every step (4.8 ms of a 10 ms step at
        # B = 256 on 2 devices)
        return jax.device_put(params, NamedSharding(self._mesh, PartitionSpec()))

    # ---- properties (sim, config, params: HighwayAdapter; shared by all B envs) -----------
    @property
    def devices_used(self) -> int:
        """Devices the batch is split over."""
        return self._mesh.devices.size

    @property
    def state(self):
        """The batched state (device arrays, leading axis B), None before reset. Donated to
        the next step: do not keep it across steps."""
        return self._state

    # ---- API ------------------------------------------------------------------------------
    def reset(self, *, seed: int | list | None = None, options: dict | None = None):
        """Reset all B envs. seed: None (continue each env's stream), an int s (env i gets
        s + i) or a list of B ints / None. options: {"params": EnvParams} from now on;
        {"reset_keys": (B, 2) uint32 key data}: env i's episode starts from reset key i
        (its later episodes from its seed's stream, as usual).
        Returns obs (B, obs_size) float32 and infos (bounds, speed, lane, t, offset, gap,
        right_open, action_mask)."""
        seeds = self._seeds(seed)
        if isinstance(seed, int):
            super().reset(seed=seed)  # VectorEnv.np_random / np_random_seed
        if options and "params" in options:
            Env(self._env.config, options["params"])  # validates; raises ValueError
            self._params = self._put_params(options["params"])
        words = np.empty((self.num_envs, 2, 2), np.uint32)
        for i, s in enumerate(seeds):
            if s is not None or self._rngs[i] is None:
                # a new stream: its first draw starts this episode (as HighwayEnv.reset)
                self._rngs[i] = seeding.np_random(s)[0]
                words[i] = self._draw(i)
            else:
                words[i] = self._pending[i]
            self._pending[i] = self._draw(i)
        if options and options.get("reset_keys") is not None:
            words[:, 0] = self._reset_keys_of(options["reset_keys"])
        self._pending_dev = jax.device_put(self._pending, self._batch_sharding)
        self._ep, self._state, packed = self._reset_fn(words, self._params)
        out = _unpack_batch(np.array(packed), self._reset_layout)
        obs = np.ascontiguousarray(out.pop("obs"))
        self._mask = out.get("action_mask")
        self._last_rewards = None
        return obs, self._with_masks(out)

    def step(self, actions):
        """Step all B envs with actions of `action_space` (NumPy, leading axis B)."""
        if self._state is None:
            raise RuntimeError("HighwayVectorEnv.step: call reset() before step()")
        a = check_action(self.mode, actions, self.num_envs)
        self._ep, self._state, packed = self._step_fn(
            self._ep, self._state, a, self._params, self._pending_dev
        )
        # the one device-to-host transfer of the step, into a writable host array of our own
        # (np.asarray of a CPU device array is a read-only view; the infos are views of this)
        packed = np.array(packed)
        out = _unpack_batch(packed[:, : self._step_size], self._layout)
        # obs contiguous for the caller's batched arithmetic; rewards float64 as Gymnasium's
        obs, rewards = np.ascontiguousarray(out.pop("obs")), out.pop("reward").astype(np.float64)
        term, trunc = out.pop("terminated"), out.pop("truncated")
        infos = self._with_masks(out)
        done = term | trunc
        if done.any():
            obs = self._autoreset(done, obs, out, infos, packed[:, self._step_size :])
        self._mask = infos.get("action_mask")
        self._last_rewards = rewards
        return obs, rewards, term, trunc, infos

    def action_masks(self) -> np.ndarray:
        """(B, n) bool: open master choices of every env now (after autoreset); n = 6, 16
        or 4 (options, combined, hybrid); continuous: (B, 1) True."""
        if self._state is None:
            raise RuntimeError("HighwayVectorEnv.action_masks: call reset() first")
        if self._mask is None:
            return np.ones((self.num_envs, self.mode.n_choices), bool)
        return self._mask.copy()

    def render(self):
        """rgb_array frame (H, W, 3) uint8 of env `render_env`."""
        i, state, reward = self.render_env, self._state, None
        if state is not None and self.render_mode is not None:
            if not 0 <= i < self.num_envs:
                raise ValueError(f"render_env={i}: must be in [0, {self.num_envs})")
            state = jax.tree_util.tree_map(lambda x: np.asarray(x[i]), state)
            if self._last_rewards is not None:
                reward = float(self._last_rewards[i])
        return self._render(state, reward, state is not None)

    def close_extras(self, **kwargs):
        self._state = self._ep = self._pending_dev = None

    # ---- helpers --------------------------------------------------------------------------
    def _seeds(self, seed) -> list:
        if seed is None:
            return [None] * self.num_envs
        if isinstance(seed, int | np.integer) and not isinstance(seed, bool):
            if seed < 0:
                raise ValueError(f"seed={seed}: must be >= 0")
            return [int(seed) + i for i in range(self.num_envs)]
        if isinstance(seed, list | tuple):
            if len(seed) != self.num_envs:
                raise ValueError(f"seed: {len(seed)} seeds for num_envs={self.num_envs}")
            for i, s in enumerate(seed):
                ok = s is None or (isinstance(s, int | np.integer) and not isinstance(s, bool))
                if not ok or (s is not None and s < 0):
                    raise ValueError(f"seed[{i}]={s!r}: must be None or an integer >= 0")
            return [None if s is None else int(s) for s in seed]
        raise ValueError(f"seed={seed!r}: must be None, an int or a list of {self.num_envs}")

    def _reset_keys_of(self, keys) -> np.ndarray:
        """Reset keys (B, 2) uint32 key data (raw keys, or typed threefry keys (B,))."""
        if isinstance(keys, jax.Array) and jnp.issubdtype(keys.dtype, jax.dtypes.prng_key):
            keys = jax.random.key_data(keys)
        k = np.asarray(keys)
        if k.shape != (self.num_envs, 2) or k.dtype != np.uint32:
            raise ValueError(
                f"options['reset_keys']: must be ({self.num_envs}, 2) uint32 key data, got "
                f"{k.dtype} of shape {k.shape}"
            )
        return k

    def _draw(self, i: int) -> np.ndarray:
        """Env i's next episode words (2, 2): what HighwayEnv.reset draws from np_random."""
        return self._rngs[i].integers(0, 2**32, size=(2, 2), dtype=np.uint32)

    def _with_masks(self, out: dict) -> dict:
        """Gymnasium's vector info: every entry present in every env (masks all True)."""
        masks = np.ones((len(out), self.num_envs), bool)  # one allocation, a row per key
        infos = {}
        for row, (k, v) in zip(masks, out.items(), strict=True):
            infos[k], infos[f"_{k}"] = v, row
        return infos

    def _autoreset(self, done, obs, out, infos, tail) -> np.ndarray:
        """Rewrite the outputs of the envs whose episode ended (SAME_STEP layout) and draw
        their next episodes' keys. Returns the observations after autoreset."""
        idx = np.flatnonzero(done)
        reset = _unpack_batch(tail[idx], self._reset_layout)
        final_obs = np.full(self.num_envs, None, dtype=object)
        for i in idx:
            final_obs[i] = obs[i].copy()
        final_info = {}
        for k, v in out.items():
            final_info[k] = np.zeros_like(v)
            final_info[k][idx] = v[idx]
            final_info[f"_{k}"] = done.copy()
        infos["final_obs"], infos["_final_obs"] = final_obs, done.copy()
        infos["final_info"], infos["_final_info"] = final_info, done.copy()
        obs = obs.copy()
        obs[idx] = reset["obs"]
        for k in out:
            if k in self._reset_keys:
                infos[k][idx] = reset[k]
            else:  # a step-only entry: the reset info has none
                infos[k][idx] = 0
                infos[f"_{k}"][idx] = False
                if not infos[f"_{k}"].any():  # no env has it (as SyncVectorEnv: no key)
                    del infos[k], infos[f"_{k}"]
        for i in idx:
            self._pending[i] = self._draw(i)
        self._pending_dev = jax.device_put(self._pending, self._batch_sharding)
        return obs
