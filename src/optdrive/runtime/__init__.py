"""optdrive's process-wide state, in one place, set explicitly by its entry points.

import optdrive      adds the XLA:CPU tuning to XLA_FLAGS (xla.py: the one setting
                     applied on import; it must precede JAX's backend, and it is a plain
                     6-13 % speed-up, so library users get it too)
configure(...)       the CLI (every command) and each sweep worker, before their first
                     JAX computation: host device count, XLA threads, compile cache.
                     Raises BackendStartedError if JAX's backend started too early
worker_env()         the environment of a sweep worker (local or Ray)
cache(maxsize)       module-level caches of compiled programs; clear_caches() empties them
files                atomic writes;  process: workers that die with their parent, Ctrl-C
"""

from __future__ import annotations

import functools
import os
import threading

from optdrive.runtime import xla
from optdrive.runtime.xla import backend_started


class BackendStartedError(RuntimeError):
    """A setting that XLA reads when JAX starts its backend came after the start."""


def _check_not_started(what: str) -> None:
    if backend_started():
        raise BackendStartedError(
            f"JAX's backend started before optdrive could set {what}: something ran a JAX "
            "computation (or jax.devices()) too early, e.g. at import; optdrive.runtime."
            "configure() must come first in the process"
        )


def configure(
    *,
    host_devices: int | None = None,
    single_thread: bool = False,
    compile_cache: str | None = None,
) -> None:
    """Set this process's JAX runtime before its first computation.

    host_devices: XLA host (CPU) devices (None: JAX's default, one). single_thread: one
    XLA thread (sweep workers: a unit is the same computation wherever it runs).
    compile_cache: folder of JAX's persistent compilation cache (None: leave as is)."""
    if host_devices is not None:
        if host_devices < 1:
            raise ValueError(f"host_devices={host_devices}: must be >= 1")
        _check_not_started(f"host_devices={host_devices}")
        import jax

        jax.config.update("jax_num_cpu_devices", host_devices)
    if single_thread:
        _check_not_started("single-threaded XLA")
        os.environ["XLA_FLAGS"] = worker_env()["XLA_FLAGS"]
    if compile_cache:
        use_compile_cache(compile_cache)


def worker_env(environ=os.environ) -> dict[str, str]:
    """The environment variables of a sweep worker: one XLA thread, tuned unless opted
    out. It replaces the worker's XLA_FLAGS, so a unit runs the same everywhere."""
    flags = xla.SINGLE_THREAD
    env = {"XLA_FLAGS": xla.tuned_flags(flags) if xla.tuning_on(environ) else flags}
    if "OPTDRIVE_XLA_TUNING" in environ:
        env["OPTDRIVE_XLA_TUNING"] = environ["OPTDRIVE_XLA_TUNING"]
    return env


def use_compile_cache(path: str) -> None:
    """Keep compiled XLA programs in `path` (shared by all workers and later runs)."""
    import jax

    jax.config.update("jax_compilation_cache_dir", str(path))
    jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.0)


_CACHES: list = []


def cache(maxsize: int = 8):
    """functools.lru_cache, registered so that clear_caches() empties it."""

    def wrap(fn):
        cached = functools.lru_cache(maxsize=maxsize)(fn)
        _CACHES.append(cached)
        return cached

    return wrap


def cache_by(key, maxsize: int = 32):
    """Like `cache`, for functions whose arguments are not all hashable: the entry is
    looked up by key(*args) (e.g. an Env's config and a mode), and computed once per key
    under a lock (compiling the same program twice in two threads is waste)."""

    def wrap(fn):
        lock = threading.RLock()

        @functools.lru_cache(maxsize=maxsize)
        def slot(_k):
            return {}

        @functools.wraps(fn)
        def cached(*args):
            k = key(*args)
            with lock:
                box = slot(k)
                if "value" not in box:
                    box["value"] = fn(*args)
                return box["value"]

        cached.cache_clear, cached.cache_info = slot.cache_clear, slot.cache_info
        _CACHES.append(cached)
        return cached

    return wrap


def clear_caches() -> None:
    """Forget every compiled program: optdrive's caches and JAX's."""
    import jax

    for c in _CACHES:
        c.cache_clear()
    jax.clear_caches()


__all__ = [
    "BackendStartedError",
    "backend_started",
    "cache",
    "cache_by",
    "clear_caches",
    "configure",
    "use_compile_cache",
    "worker_env",
]
