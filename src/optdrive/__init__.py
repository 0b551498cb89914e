"""optdrive: safe highway driving with hierarchical RL over hybrid options, in JAX."""

from optdrive.runtime import xla as _xla

_xla.tune_cpu()  # before anything here can start JAX's backend (see optdrive.runtime.xla)

from optdrive.sim import Env, EnvParams, SimConfig, SimState, make  # noqa: E402

__version__ = "0.1.0"
__all__ = ["Env", "EnvParams", "SimConfig", "SimState", "load_pretrained", "make", "__version__"]


SUBPACKAGES = (
    "agents", "bench", "cli", "experiments", "gym", "gym_vector", "options", "rollout",
    "runtime", "sim", "train", "viz",
)  # fmt: skip


def __getattr__(name: str):
    """`optdrive.train` (and the other subpackages) after a bare `import optdrive`, imported
    on first use (PEP 562): importing them all here would load the whole stack."""
    if name in SUBPACKAGES:
        import importlib

        return importlib.import_module(f"optdrive.{name}")
    raise AttributeError(f"module 'optdrive' has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(SUBPACKAGES))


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
