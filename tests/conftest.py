import os

# Tests run on CPU in float32, one thread pool per process; keep XLA from grabbing both cores
# twice when pytest-xdist is not used.
os.environ.setdefault("JAX_PLATFORMS", "cpu")
