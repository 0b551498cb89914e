"""The benchmark's tasks as Gymnasium environments (entry points of the ids that
runtime.registration registers, one per task of the full suite):

    env = gymnasium.make("optdrive/Overtaking-v0", mode="hybrid")
    venv = gymnasium.make_vec("optdrive/Density24-v0", num_envs=10,
                              vectorization_mode="vector_entry_point")

Each is `optdrive.gym.HighwayEnv` (or `HighwayVectorEnv`) on the task's SimConfig and
EnvParams: its road, scenario, traffic and episode length (truncated at the task's
steps). Gymnasium's seeds draw other episodes than the task's fixed keys; `optdrive
score` (benchmark.score) drives those.
"""

from __future__ import annotations

from optdrive.benchmark.suite import gym_task
from optdrive.gym import HighwayEnv
from optdrive.gym_vector import HighwayVectorEnv

_FIXED = ("config", "params", "scenario")


def _check(task: str, kwargs: dict) -> None:
    fixed = sorted(k for k in kwargs if k in _FIXED)
    if fixed:
        raise ValueError(f"task={task!r}: fixes {fixed}; choose mode or render_mode only")


def make_task_env(task: str, **kwargs) -> HighwayEnv:
    """The single env of task `task` (of the full suite); kwargs: mode, render_mode."""
    _check(task, kwargs)
    t = gym_task(task)
    return HighwayEnv(config=t.config, params=t.params, **kwargs)


def make_task_vector_env(num_envs: int = 1, task: str = "overtaking", **kwargs):
    """The vector env of task `task` with `num_envs` envs; kwargs: mode, render_mode,
    devices (as HighwayVectorEnv)."""
    _check(task, kwargs)
    t = gym_task(task)
    return HighwayVectorEnv(num_envs, config=t.config, params=t.params, **kwargs)
