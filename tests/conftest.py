import atexit
import os
import shutil
import tempfile

# Tests run on CPU in float32, one thread pool per process; keep XLA from grabbing both cores
# twice when pytest-xdist is not used.
os.environ.setdefault("JAX_PLATFORMS", "cpu")

# One persistent compilation cache for the whole session, inherited by the subprocesses and
# worker processes the tests start: a program compiled once is loaded, not compiled, again.
if "JAX_COMPILATION_CACHE_DIR" not in os.environ:
    _cache = tempfile.mkdtemp(prefix="optdrive-test-jax-cache-")
    os.environ["JAX_COMPILATION_CACHE_DIR"] = _cache
    atexit.register(shutil.rmtree, _cache, ignore_errors=True)
os.environ.setdefault("JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS", "0")


def pytest_configure(config):
    """The fast tier (a selection without the slow tests, the default) compiles with LLVM
    at -O0. Its programs run a few steps each, so compilation is nearly all of its time;
    -O0 compiles them ~40 % faster (7.5 -> 4.5 s for one env step). The slow tier, which
    trains and runs long rollouts, keeps XLA's default (-O2), the code users run. Set
    here, before any test module imports JAX, and inherited by xdist workers and the
    subprocesses tests start."""
    if "not slow" in (config.option.markexpr or ""):
        from optdrive.runtime.xla import with_flag

        flags = os.environ.get("XLA_FLAGS", "")
        os.environ["XLA_FLAGS"] = with_flag(flags, "--xla_backend_optimization_level", 0)
