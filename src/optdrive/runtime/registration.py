"""The Gymnasium ids optdrive registers: process state, set once, importable on its own.

`import optdrive` calls `register_gym_envs()`; code that builds envs by id without relying
on that side effect (the benchmarks) calls it itself. The entry points are strings, so
registering imports neither optdrive.gym nor JAX's backend.

  optdrive/Highway-v0   the highway, any scenario and SimConfig (optdrive.gym)
  TASK_IDS              one id per task of the benchmark's full suite (benchmark.suite),
                        e.g. optdrive/Overtaking-v0, optdrive/CutIn-v0,
                        optdrive/Density24-v0: its SimConfig, traffic and episode length
                        fixed (kwargs: mode, render_mode)
"""

from __future__ import annotations

HIGHWAY_ID = "optdrive/Highway-v0"

TASK_IDS = {
    "optdrive/Overtaking-v0": "overtaking",
    "optdrive/CutIn-v0": "cut_in",
    "optdrive/Density1-v0": "density_1",
    "optdrive/Density3-v0": "density_3",
    "optdrive/Density5-v0": "density_5",
    "optdrive/Density8-v0": "density_8",
    "optdrive/Density12-v0": "density_12",
    "optdrive/Density16-v0": "density_16",
    "optdrive/Density24-v0": "density_24",
    "optdrive/Hwsim-v0": "hwsim",
    "optdrive/TrafficMixed-v0": "traffic_mixed",
    "optdrive/TrafficIdm-v0": "traffic_idm",
    "optdrive/TrafficRule-v0": "traffic_rule",
    "optdrive/TrafficFast-v0": "traffic_fast",
    "optdrive/TrafficSpread-v0": "traffic_spread",
    "optdrive/TrafficLorry-v0": "traffic_lorry",
}
"""Gymnasium id -> task name of the benchmark's full suite (the tests check they match)."""


def register_gym_envs() -> None:
    """Register "optdrive/Highway-v0" and the benchmark's task ids (single and vector
    entry points), once."""
    import gymnasium

    if HIGHWAY_ID not in gymnasium.registry:
        gymnasium.register(
            id=HIGHWAY_ID,
            entry_point="optdrive.gym:HighwayEnv",
            vector_entry_point="optdrive.gym_vector:HighwayVectorEnv",
        )
    for env_id, task in TASK_IDS.items():
        if env_id not in gymnasium.registry:
            gymnasium.register(
                id=env_id,
                entry_point="optdrive.benchmark.envs:make_task_env",
                vector_entry_point="optdrive.benchmark.envs:make_task_vector_env",
                kwargs={"task": task},
            )
