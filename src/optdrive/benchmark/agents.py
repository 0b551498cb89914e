"""What `optdrive score` drives: an `Agent`, either a JAX policy (compiled with the task's
episodes into one program per task group: `rollout.rollouts`) or a NumPy callable
(stepped through `optdrive.gym_vector.HighwayVectorEnv`).

    fixed("idm")                       the IDM/MOBIL reference ego (rollout.fixed_policy)
    pretrained("hybrid")               a shipped policy (train.pretrained.load_pretrained)
    from_run("runs/hybrid", "best")    a trained run directory (train.trained.TrainedRun)
    from_policy(policy, params)        a JAX policy of your own (rollout.Policy), compiled
                                       with the task's episodes like the shipped ones
    from_callable(fn, "hybrid")        a NumPy callable, batched over the task's episodes
    from_sb3("model.zip", "PPO")       a Stable-Baselines3 model (the optional 'sb3'
                                       extra), through its predict

The callable's signature, B = the task's episodes, in the vector env's action format
(optdrive.gym.action_space, batched):

    continuous  fn(obs (B, obs_size) float32) -> (B, 2) float in [-1, 1]
    options     fn(obs, mask (B, 6) bool) -> (B,) int      (the open choices: mask)
    combined    fn(obs, mask (B, 16) bool) -> (B,) int
    hybrid      fn(obs, mask (B, 4) bool) -> ((B, 1) float in [-1, 1], (B,) int)

A mode with a discrete choice passes the action mask as the second argument (a choice
outside it is overridden by the options: the benchmark counts it as an intervention).
"""

from __future__ import annotations

import importlib
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import jax
import numpy as np

from optdrive.options.modes import MODES, Mode, get_mode
from optdrive.rollout.policy import FIXED, Policy, fixed_policy
from optdrive.sim.env import Env

SB3_ALGOS = ("PPO", "A2C", "DQN", "DDPG", "TD3", "SAC", "MaskablePPO")
"""Stable-Baselines3 algorithms `from_sb3` loads (MaskablePPO from sb3-contrib)."""


@dataclass(frozen=True, eq=False)
class Agent:
    """A driver to score in `mode`.

    make_policy(env) -> rollout Policy (the compiled path), with policy_params its
    params; or act: the NumPy callable (module docstring), stepped through the vector
    env. obs_size: the observation length it expects (None: any). kind: fixed,
    pretrained, run, policy, callable or sb3 (what `describe` reports)."""

    name: str
    mode: Mode
    kind: str
    make_policy: Callable[[Env], Policy] | None = None
    policy_params: Any = None
    act: Callable | None = None
    obs_size: int | None = None

    @property
    def compiled(self) -> bool:
        """Whether it drives as a JAX policy inside the compiled rollout."""
        return self.make_policy is not None

    def describe(self) -> dict:
        return {"name": self.name, "kind": self.kind, "mode": self.mode.name}


def fixed(name: str = "idm") -> Agent:
    """A fixed policy of rollout.FIXED (the IDM/MOBIL ego: 'idm'), continuous mode."""
    if name not in FIXED:
        raise ValueError(f"fixed={name!r}: must be one of {FIXED}")
    return Agent(name, get_mode("continuous"), "fixed", lambda env: fixed_policy(name, env))


def from_trained(run, name: str, kind: str = "run", i: int = 0) -> Agent:
    """The greedy master of the i-th loaded seed of a `TrainedRun`."""
    from optdrive.sim.observation import obs_size

    policy = run.policy
    return Agent(
        name,
        run.learner.mode,
        kind,
        lambda env: policy,
        run.seed_params(i),
        obs_size=obs_size(run.config.sim),
    )


def pretrained(name: str) -> Agent:
    """The policy of setup `name` shipped with the package."""
    from optdrive.train.pretrained import load_pretrained

    return from_trained(load_pretrained(name), name, "pretrained")


def from_run(path, which: str = "best") -> Agent:
    """The policy of a run directory: 'best' (the paper's selection rule), 'final' (seed
    0's final parameters) or an evaluated episode number (seed 0)."""
    from optdrive.train.trained import TrainedRun

    path = Path(path)
    if not (path / "config.json").exists():
        raise ValueError(f"run={path}: not a run directory (no config.json)")
    return from_trained(TrainedRun.load(path, which), f"{path} ({which})", "run")


def from_policy(policy: Policy, params=None, name: str = "policy", obs_size=None) -> Agent:
    """A JAX policy (`rollout.Policy`: a `mode` and a pure act(key, state, obs, params,
    env_params)) with its parameters `params`, driven inside the compiled rollout: e.g. a
    network trained in JAX, without a round trip through NumPy at every step. The
    benchmark's probe recomputes its action with a fixed key, so the safety layer's change
    is exact for a deterministic policy (a greedy or mean action)."""
    if not callable(getattr(policy, "act", None)) or not hasattr(policy, "mode"):
        raise ValueError(
            f"policy={policy!r}: needs a mode and act(key, state, obs, params, env_params) "
            "(optdrive.rollout.Policy)"
        )
    return Agent(
        name, get_mode(policy.mode), "policy", lambda env: policy, params, obs_size=obs_size
    )


def from_callable(fn: Callable, mode: Mode | str, name: str = "callable", obs_size=None):
    """A batched NumPy callable driving `mode` (signature: the module docstring)."""
    if not callable(fn):
        raise ValueError(f"agent={fn!r}: not callable")
    return Agent(name, get_mode(mode), "callable", act=fn, obs_size=obs_size)


def load_callable(spec: str) -> Callable:
    """The callable `module:name` (imported)."""
    mod, _, attr = spec.partition(":")
    if not mod or not attr:
        raise ValueError(f"callable={spec!r}: must be 'module:name'")
    try:
        return getattr(importlib.import_module(mod), attr)
    except (ImportError, AttributeError) as e:
        raise ValueError(f"callable={spec!r}: cannot import it ({e})") from None


def policy_callable(run, i: int = 0) -> Callable:
    """The greedy master of the i-th seed of a `TrainedRun` as a batched NumPy callable
    (the signature of the module docstring): the pretrained path's policy, for the vector
    env's path."""
    mode, params = run.learner.mode, run.seed_params(i)
    greedy = jax.jit(jax.vmap(run.learner.greedy, (None, 0, 0)))

    def act(obs, mask=None):
        obs = np.asarray(obs, np.float32)
        if mask is None:
            mask = np.ones((obs.shape[0], mode.n_choices), bool)
        a_cont, a_disc = jax.device_get(greedy(params, obs, np.asarray(mask, bool)))
        return action_of_pair(mode, np.asarray(a_cont, np.float32), np.asarray(a_disc))

    return act


def action_of_pair(mode: Mode, a_cont, a_disc):
    """A batch of stored pairs (a_cont (B, C), a_disc (B,)) in the vector env's action
    format of `mode`: a_cont (continuous), a_disc (choices only) or (a_cont, a_disc)."""
    if not mode.discrete:
        return a_cont
    return a_disc if mode.cont_dim == 0 else (a_cont, a_disc)


# ---- Stable-Baselines3 ------------------------------------------------------------------
def _sb3_class(algo: str):
    if algo not in SB3_ALGOS:
        raise ValueError(f"algo={algo!r}: must be one of {SB3_ALGOS}")
    try:
        if algo == "MaskablePPO":
            from sb3_contrib import MaskablePPO

            return MaskablePPO
        import stable_baselines3

        return getattr(stable_baselines3, algo)
    except ImportError:
        need = "sb3-contrib" if algo == "MaskablePPO" else "stable-baselines3"
        raise ValueError(
            f"sb3: --algo {algo} needs {need}, which is not installed (pip install 'optdrive[sb3]')"
        ) from None


def mode_of_space(space, mode: Mode | str | None = None) -> Mode:
    """The mode whose Gymnasium action space (optdrive.gym.action_space) is `space`; with
    `mode` given, a ValueError unless it is that one."""
    from optdrive.gym import action_space

    fits = [m for m in MODES.values() if action_space(m) == space]
    if mode is not None:
        m = get_mode(mode)
        if m not in fits:
            drives = f"mode {fits[0].name!r}'s" if fits else "no mode's"
            raise ValueError(
                f"mode={m.name!r}: the model's action space {space} is {drives}, not "
                f"{action_space(m)}"
            )
        return m
    if not fits:
        raise ValueError(
            f"sb3: the model's action space {space} is no mode's (continuous Box(2), options "
            "Discrete(6), combined Discrete(16), hybrid Tuple(Box(1), Discrete(4)))"
        )
    return fits[0]


def sb3_agent(model, mode: Mode | str | None = None, name: str = "sb3", masked=False) -> Agent:
    """A loaded SB3 model (anything with predict, action_space, observation_space) as an
    Agent: model.predict(obs, deterministic=True) on the batch, with action_masks=mask
    where `masked` (MaskablePPO)."""
    m = mode_of_space(model.action_space, mode)
    shape = getattr(model.observation_space, "shape", None)
    if shape is None or len(shape) != 1:
        raise ValueError(f"sb3: observation space {model.observation_space}: must be a 1-D Box")

    def act(obs, mask=None):
        kw = {"action_masks": mask} if masked and mask is not None else {}
        a, _ = model.predict(obs, deterministic=True, **kw)
        a = np.asarray(a)
        return a.astype(np.int64).reshape(-1) if m.cont_dim == 0 else a.astype(np.float32)

    return Agent(name, m, "sb3", act=act, obs_size=int(shape[0]))


def from_sb3(path, algo: str, mode: Mode | str | None = None) -> Agent:
    """An SB3 model file trained on an optdrive env (its mode from its action space)."""
    cls = _sb3_class(algo)
    path = Path(path)
    if not path.exists() and not path.with_suffix(".zip").exists():
        raise ValueError(f"sb3={path}: no such model file")
    model = cls.load(str(path), device="cpu")
    return sb3_agent(model, mode, f"{algo} {path.name}", masked=algo == "MaskablePPO")


def resolve(agent, mode: Mode | str | None = None) -> Agent:
    """An Agent from what `score` accepts: an Agent; 'idm' or another FIXED name; a
    shipped setup's name; a run directory; a TrainedRun; or a callable (with `mode`).
    With `mode` given for anything but a callable, a ValueError unless the agent drives it."""
    from optdrive.train.pretrained import available
    from optdrive.train.trained import TrainedRun

    if isinstance(agent, Agent):
        a = agent
    elif isinstance(agent, TrainedRun):
        a = from_trained(agent, str(agent.path))
    elif isinstance(agent, str | Path):
        s = str(agent)
        if s in FIXED:
            a = fixed(s)
        elif s in available():
            a = pretrained(s)
        elif Path(s).is_dir():
            a = from_run(s)
        else:
            raise ValueError(
                f"agent={s!r}: not a fixed policy {FIXED}, a shipped policy {available()} "
                "or a run directory"
            )
    elif callable(agent):
        if mode is None:
            raise ValueError("mode: required for a callable agent (the mode it drives)")
        return from_callable(agent, mode, getattr(agent, "__name__", "callable"))
    else:
        raise ValueError(f"agent={agent!r}: not an Agent, a name, a run or a callable")
    if mode is not None and get_mode(mode) != a.mode:
        raise ValueError(
            f"mode={get_mode(mode).name!r}: agent {a.name} drives mode {a.mode.name!r}"
        )
    return a


__all__ = [
    "Agent",
    "SB3_ALGOS",
    "action_of_pair",
    "fixed",
    "from_callable",
    "from_policy",
    "from_run",
    "from_sb3",
    "from_trained",
    "load_callable",
    "mode_of_space",
    "policy_callable",
    "pretrained",
    "resolve",
    "sb3_agent",
]
