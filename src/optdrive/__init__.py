"""optdrive: safe highway driving with hierarchical RL over hybrid options, in JAX."""

from optdrive.runtime import xla as _xla

_xla.tune_cpu()  # before anything here can start JAX's backend (see optdrive.runtime.xla)

from optdrive.sim import Env, EnvParams, SimConfig, SimState, make  # noqa: E402

__version__ = "0.1.0"
__all__ = ["Env", "EnvParams", "SimConfig", "SimState", "load_pretrained", "make", "__version__"]


def load_pretrained(name: str):
    """The trained policy of setup `name` shipped with the package, as a one-seed
    `optdrive.train.TrainedRun` (see optdrive.train.pretrained)."""
    from optdrive.train.pretrained import load_pretrained as load

    return load(name)


def _register() -> None:
    # Registered on import; the entry point string keeps gymnasium's import lazy.
    try:
        import gymnasium
    except ImportError:  # gymnasium is a core dependency; tolerate a partial install
        return
    if "optdrive/Highway-v0" not in gymnasium.registry:
        gymnasium.register(
            id="optdrive/Highway-v0",
            entry_point="optdrive.gym:HighwayEnv",
            vector_entry_point="optdrive.gym_vector:HighwayVectorEnv",
        )


_register()
