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
    try:
        import gymnasium  # noqa: F401
    except ImportError:  # gymnasium is a core dependency; tolerate a partial install
        return
    from optdrive.runtime.registration import register_gym_envs

    register_gym_envs()


_register()
