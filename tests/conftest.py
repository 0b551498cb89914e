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
    """The fast tier (a selection without the slow tests, the default) compiles for
    compile speed. Its programs run a few steps each, so compilation is nearly all of its
    time: LLVM at -O0 (one env step compiles in 4.5 s instead of 7.5 s), and XLA:CPU's
    older elementwise emitter instead of its fusion emitters (halves the rest: 6.8 -> 3.7 s
    for one env step at -O0, 40 -> 19 ms for each op run eagerly). The slow tier, which
    trains and runs long rollouts, keeps XLA's defaults, the code users run. Set here,
    before any test module imports JAX, and inherited by xdist workers and the
    subprocesses tests start."""
    if "not slow" in (config.option.markexpr or ""):
        from optdrive.runtime.xla import with_flag

        flags = os.environ.get("XLA_FLAGS", "")
        flags = with_flag(flags, "--xla_backend_optimization_level", 0)
        os.environ["XLA_FLAGS"] = with_flag(flags, "--xla_cpu_use_fusion_emitters", "false")
