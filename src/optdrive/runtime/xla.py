"""XLA:CPU code generation tuned for optdrive's programs, and whether JAX's backend started.

XLA:CPU emits an elementwise fusion as nested loops over the output's dimensions and
leaves the innermost loop to LLVM. LLVM fully unrolls an innermost loop of a few dozen
iterations with a small body, and neither of its vectorisers turns that straight-line
code back into SIMD: every fusion whose minor dimension is 16 to 67 (the bias + ReLU of
the 32- and 16-wide layers, Adam on their kernels, the slices of the 66/67-wide
observations) ran as scalar code, 3-7x slower per element than the 64-wide ones (read off
the LLVM IR of the training program). `-unroll-full-max-count=8` keeps loops of more than
8 iterations as loops, which the loop vectoriser vectorises. The training program runs
6-13 % faster for every setup (two processes at once, one per core, swapped); values
change at rounding level only (reductions may be vectorised in another order).

XLA reads XLA_FLAGS when JAX starts its CPU backend, so `import optdrive` adds the option
to the environment (the earliest point optdrive runs; it is a plain speed-up, so library
users get it too); imported after the backend started, optdrive warns that it cannot apply
it. It is left out where XLA_FLAGS already passes LLVM options (`--xla_backend_extra_options`)
or OPTDRIVE_XLA_TUNING=0.

Whether the backend started: JAX has no public query (`backends_are_initialized` lives in
jax._src; `jax.extend.backend.backends()` would start it). Its documented config options
that "must be set before JAX is initialized" are validated, though: updating one to
another value raises RuntimeError once a backend exists. `backend_started` updates such an
option (the CPU topology timeout, which nothing here uses; else the CPU device count)
and puts it back.
"""

from __future__ import annotations

import os
import sys
import warnings

LLVM_OPTIONS = "-unroll-full-max-count=8"
FLAG = "--xla_backend_extra_options"
# flags only: XLA silently ignores every flag after a token that is not one (name=value)
SINGLE_THREAD = "--xla_cpu_multi_thread_eigen=false"
COMPILE_SPEED = {"xla_backend_optimization_level": 0, "xla_cpu_use_fusion_emitters": False}
"""Per-program XLA options (jax.jit(..., compiler_options=...)) that compile for compile
speed: LLVM -O0 and XLA's older elementwise emitter, as the fast test tier's XLA_FLAGS
(tests/conftest.py). For programs that run for seconds and compile for tens: the quick
budget's test density program compiled in 17-19 s instead of 35-44 s and ran in 6 s
instead of 2.4 s (EPYC VM under load), with the same mean reward to 1e-7."""
# options JAX refuses to change once a backend exists; the first is used by nothing here
_PROBES = ("jax_cpu_get_local_topology_timeout_minutes", "jax_num_cpu_devices")


def with_flag(flags: str, name: str, value) -> str:
    """XLA_FLAGS `flags` with `name=value` put first, unless they already set `name`.
    First, because XLA silently ignores every flag after a token that is not one (a bare
    `name=value`, say)."""
    if name in flags:
        return flags
    return f"{name}={value} {flags}".strip()


def tuned_flags(flags: str) -> str:
    """XLA_FLAGS `flags` with the LLVM option first (unchanged if they pass LLVM options)."""
    return with_flag(flags, FLAG, LLVM_OPTIONS)


def tuning_on(environ=os.environ) -> bool:
    return environ.get("OPTDRIVE_XLA_TUNING", "1") != "0"


def tune_cpu(environ=os.environ) -> bool:
    """Add the option to environ['XLA_FLAGS'] unless opted out (OPTDRIVE_XLA_TUNING=0).
    Returns whether XLA_FLAGS now carries it. Warns if this process's environment was
    tuned after JAX's backend started: it then applies only to processes started from it."""
    if not tuning_on(environ):
        return False
    flags = environ.get("XLA_FLAGS", "")
    environ["XLA_FLAGS"] = tuned_flags(flags)
    applied = f"{FLAG}={LLVM_OPTIONS}" in environ["XLA_FLAGS"]
    if applied and FLAG not in flags and environ is os.environ and backend_started():
        warnings.warn(
            "optdrive was imported after JAX started its backend: the XLA:CPU tuning "
            f"({FLAG}={LLVM_OPTIONS}) applies only to processes started from now on; "
            "import optdrive first for 6-13 % faster training on CPU",
            RuntimeWarning,
            stacklevel=3,
        )
    return applied


def backend_started() -> bool:
    """Whether JAX started a backend in this process (public API only, see the docstring).
    False where this JAX has none of the probed options (older than optdrive supports
    well): the check then passes, as it did before it existed."""
    if "jax" not in sys.modules:  # no JAX, no backend; and importing it here starts nothing
        return False
    import jax

    for name in _PROBES:
        try:
            value = getattr(jax.config, name)
        except AttributeError:
            continue
        try:
            jax.config.update(name, value + 1)
        except RuntimeError:
            return True
        jax.config.update(name, value)
        return False
    return False
