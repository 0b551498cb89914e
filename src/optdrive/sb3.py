"""Stable-Baselines3 adapter: `SB3VecEnv`, an SB3 `VecEnv` over `HighwayVectorEnv`.

SB3 takes its own VecEnv API, not Gymnasium 1.x vector envs. This adapter steps the B envs
of one `optdrive.gym_vector.HighwayVectorEnv` (one jitted call per step) and speaks SB3's
conventions, as its `DummyVecEnv` over B single `HighwayEnv`s seeded alike would (the
tests compare the two step by step):

    from stable_baselines3 import PPO
    from optdrive.sb3 import make_vec_env

    venv = make_vec_env(16, mode="continuous")              # or "optdrive/Overtaking-v0", ...
    model = PPO("MlpPolicy", venv).learn(100_000)

- step_wait returns obs (B, obs_size) float32, rewards (B,) float32, dones (B,) bool
  (terminated | truncated) and a list of B info dicts: the step's info of each env.
- Where an episode ended, obs[i] is already the next episode's first observation (the
  vector env's autoreset); infos[i]["terminal_observation"] is the observation the episode
  ended in (the vector env's info["final_obs"][i]), infos[i] the info of its last step
  (info["final_info"]) and reset_infos[i] the new episode's reset info.
- infos[i]["TimeLimit.truncated"]: the episode hit its step limit (truncated, not
  terminated by a collision), so SB3 bootstraps from terminal_observation.
- Modes with a master choice (options, combined, hybrid): `action_masks()` (B, n) bool
  and env_method("action_masks") (B rows, as sb3-contrib's MaskablePPO reads them), and
  infos[i]["action_mask"]: the open choices of the observation returned (after an
  autoreset, the new episode's), the mask the next action is chosen under.
- seed(s) seeds env i with s + i at the next reset(), as SB3's VecEnvs do; env i then
  matches `HighwayEnv` reset with that seed. set_options(dict) passes the vector env's
  reset options ({"params": EnvParams}, {"reset_keys": ...}) to the next reset().

stable-baselines3 is the optional 'sb3' extra: `import optdrive` does not import this
module; importing it imports stable_baselines3. SB3's algorithms do not take Tuple action
spaces, so the hybrid mode's adapter works, but no SB3 algorithm trains on it.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

try:
    from stable_baselines3.common.vec_env import VecEnv
except ImportError:  # the optional extra: say what to install, not a bare ImportError
    raise ImportError(
        "optdrive.sb3 needs stable-baselines3, which is not installed (pip install 'optdrive[sb3]')"
    ) from None

from optdrive.gym_vector import HighwayVectorEnv

__all__ = ["SB3VecEnv", "make_vec_env"]

# vector-info entries that are not one env's info (SAME_STEP autoreset's bookkeeping)
_NOT_PER_ENV = ("final_obs", "final_info")


def _rows(info: dict, b: int) -> list[dict]:
    """Gymnasium's vector info (key -> (B, ...) array, `_key` -> (B,) mask) as B dicts,
    each holding the entries its mask marks: Python scalars, or NumPy rows."""
    rows: list[dict] = [{} for _ in range(b)]
    for k, v in info.items():
        if k.startswith("_") or k in _NOT_PER_ENV:
            continue
        v = np.asarray(v)
        vals = v.tolist() if v.ndim == 1 else list(v)  # one conversion per key, not per env
        mask = info.get(f"_{k}")
        for i in range(b) if mask is None or mask.all() else np.flatnonzero(mask):
            rows[i][k] = vals[i]
    return rows


class SB3VecEnv(VecEnv):
    """SB3's VecEnv over one `HighwayVectorEnv` `venv` (its B envs; the module docstring
    says what step_wait returns). observation_space / action_space are one env's, as SB3
    expects. The B envs are one vector env: they share its attributes, so get_attr gives
    B copies of one value, set_attr and env_method act on the vector env once (for all
    indices, or a ValueError), except env_method("action_masks") (each env's row) and
    "render" (each env's frame)."""

    def __init__(self, venv: HighwayVectorEnv):
        if not isinstance(venv, HighwayVectorEnv):
            raise ValueError(
                f"venv={type(venv).__name__}: must be an optdrive HighwayVectorEnv (what "
                "gymnasium.make_vec('optdrive/...', vectorization_mode='vector_entry_point') "
                "returns); wrap this VecEnv in SB3's wrappers instead (VecMonitor, VecNormalize)"
            )
        self.venv = venv
        self._actions = None
        self._next_options: dict = {}  # not _reset_options: a VecEnv method
        super().__init__(venv.num_envs, venv.single_observation_space, venv.single_action_space)

    @property
    def mode(self):
        """The vector env's Mode (options.modes)."""
        return self.venv.mode

    # ---- VecEnv API -----------------------------------------------------------------------
    def reset(self) -> np.ndarray:
        """Reset all envs: with the seeds of the last seed() (then forgotten) and the options
        of the last set_options(). Returns obs (B, obs_size) float32."""
        seeds = None if all(s is None for s in self._seeds) else list(self._seeds)
        obs, info = self.venv.reset(seed=seeds, options=self._next_options or None)
        self.reset_infos = self._with_masks(_rows(info, self.num_envs))
        self._reset_seeds()
        self._next_options = {}
        return obs

    def step_async(self, actions) -> None:
        self._actions = actions

    def step_wait(self):
        if self._actions is None:
            raise RuntimeError("SB3VecEnv.step_wait: call step_async(actions) first")
        actions, self._actions = self._actions, None
        obs, rewards, term, trunc, info = self.venv.step(actions)
        b = self.num_envs
        rows = _rows(info, b)
        done = term | trunc
        limit = (trunc & ~term).tolist()
        if done.any():
            final = _rows(info["final_info"], b)
            for i in np.flatnonzero(done):
                self.reset_infos[i] = rows[i]  # the new episode's reset info
                rows[i] = final[i]
                rows[i]["terminal_observation"] = info["final_obs"][i]
        for i in range(b):
            rows[i]["TimeLimit.truncated"] = limit[i]
        return obs, rewards.astype(np.float32), done, self._with_masks(rows)

    def close(self) -> None:
        self.venv.close()

    def seed(self, seed: int | None = None) -> Sequence[int | None]:
        """Seeds s + i for env i at the next reset() (None: a random s)."""
        if seed is not None and (isinstance(seed, bool) or not isinstance(seed, int | np.integer)):
            raise ValueError(f"seed={seed!r}: must be None or an integer >= 0")
        return super().seed(None if seed is None else int(seed))

    def set_options(self, options: dict | None = None) -> None:
        """Reset options of the vector env for the next reset(): one dict for all envs
        ({"params": EnvParams}, {"reset_keys": (B, 2) uint32}; HighwayVectorEnv.reset)."""
        if options is not None and not isinstance(options, dict):
            raise ValueError(
                f"options: one dict for all {self.num_envs} envs (they are one vector env, "
                f"with one set of reset options), got {type(options).__name__}"
            )
        self._next_options = dict(options or {})

    def action_masks(self) -> np.ndarray:
        """(B, n) bool: the open master choices of every env now (continuous: (B, 1) True)."""
        return self.venv.action_masks()

    def get_attr(self, attr_name: str, indices=None) -> list[Any]:
        value = getattr(self.venv, attr_name)  # AttributeError as SB3's has_attr expects
        return [value for _ in self._get_indices(indices)]

    def set_attr(self, attr_name: str, value: Any, indices=None) -> None:
        self._all(indices, f"set_attr({attr_name!r})")
        setattr(self.venv, attr_name, value)

    def env_method(self, method_name: str, *method_args, indices=None, **method_kwargs):
        idx = list(self._get_indices(indices))
        if method_name == "action_masks":
            masks = self.action_masks()
            return [masks[i] for i in idx]
        if method_name == "render":
            return [self._frame(i) for i in idx]
        self._all(indices, f"env_method({method_name!r})")
        out = getattr(self.venv, method_name)(*method_args, **method_kwargs)
        return [out for _ in idx]

    def env_is_wrapped(self, wrapper_class, indices=None) -> list[bool]:
        # the B envs are one vector env, never a Gymnasium wrapper of a single env
        return [False for _ in self._get_indices(indices)]

    def get_images(self) -> Sequence[np.ndarray | None]:
        return [self._frame(i) for i in range(self.num_envs)]

    # ---- helpers --------------------------------------------------------------------------
    def _with_masks(self, rows: list[dict]) -> list[dict]:
        if self.venv.mode.discrete:
            masks = self.venv.action_masks()
            for i, row in enumerate(rows):
                row["action_mask"] = masks[i]
        return rows

    def _frame(self, i: int):
        keep, self.venv.render_env = self.venv.render_env, i
        try:
            return self.venv.render()
        finally:
            self.venv.render_env = keep

    def _all(self, indices, what: str) -> None:
        """A ValueError unless `indices` names every env (what acts on the one vector env)."""
        idx = sorted(set(self._get_indices(indices)))
        if idx != list(range(self.num_envs)):
            raise ValueError(
                f"{what}: indices={indices!r}: the {self.num_envs} envs are one vector env "
                "sharing its attributes; act on all of them (indices=None)"
            )


def make_vec_env(num_envs: int = 8, env_id: str = "optdrive/Highway-v0", **kwargs) -> SB3VecEnv:
    """`SB3VecEnv` over gymnasium.make_vec(env_id, num_envs) (its vector entry point, a
    `HighwayVectorEnv`): "optdrive/Highway-v0" with kwargs mode, scenario, params, SimConfig
    fields, ...; or a benchmark task's id ("optdrive/Overtaking-v0", ...) with mode."""
    import gymnasium

    from optdrive.runtime.registration import register_gym_envs

    register_gym_envs()
    venv = gymnasium.make_vec(
        env_id, num_envs=num_envs, vectorization_mode="vector_entry_point", **kwargs
    )
    return SB3VecEnv(venv)
