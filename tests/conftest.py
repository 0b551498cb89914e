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
