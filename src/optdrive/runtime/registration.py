"""The Gymnasium ids optdrive registers: process state, set once, importable on its own.

`import optdrive` calls `register_gym_envs()`; code that builds envs by id without relying
on that side effect (the benchmarks) calls it itself. The entry points are strings, so
registering imports neither optdrive.gym nor JAX's backend.
"""

from __future__ import annotations

HIGHWAY_ID = "optdrive/Highway-v0"


def register_gym_envs() -> None:
    """Register "optdrive/Highway-v0" (single and vector entry points), once."""
    import gymnasium

    if HIGHWAY_ID not in gymnasium.registry:
        gymnasium.register(
            id=HIGHWAY_ID,
            entry_point="optdrive.gym:HighwayEnv",
            vector_entry_point="optdrive.gym_vector:HighwayVectorEnv",
        )
