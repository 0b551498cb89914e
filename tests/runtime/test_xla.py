"""The XLA:CPU tuning set on import, the worker environment, and the check that JAX's
backend has not started before the runtime is configured (optdrive.runtime)."""

import os
import subprocess
import sys

import pytest

from optdrive import runtime
from optdrive.runtime import xla

TUNED = f"{xla.FLAG}={xla.LLVM_OPTIONS}"


def test_tuned_flags_come_first_and_keep_the_others():
    # first: XLA ignores the flags after a token that is not a flag
    assert xla.tuned_flags("") == TUNED
    flags = xla.tuned_flags("--xla_force_host_platform_device_count=2 not_a_flag=1")
    assert flags.split() == [TUNED, "--xla_force_host_platform_device_count=2", "not_a_flag=1"]


def test_tuned_flags_leave_users_llvm_options_alone():
    mine = "--xla_backend_extra_options=-some-llvm-option=1"
    assert xla.tuned_flags(mine) == mine


def test_tune_cpu_opt_out_and_idempotent():
    env = {"OPTDRIVE_XLA_TUNING": "0", "XLA_FLAGS": "--a=1"}
    assert not xla.tune_cpu(env)
    assert env["XLA_FLAGS"] == "--a=1"
    env = {"XLA_FLAGS": "--a=1"}
    assert xla.tune_cpu(env) and xla.tune_cpu(env)
    assert env["XLA_FLAGS"].split() == [TUNED, "--a=1"]


def test_with_flag_keeps_a_flag_already_set():
    name = "--xla_force_host_platform_device_count"
    assert xla.with_flag("--a=1", name, 2).split() == [f"{name}=2", "--a=1"]
    assert xla.with_flag(f"--a=1 {name}=4", name, 2) == f"--a=1 {name}=4"


def test_worker_env_is_single_threaded_tuned_and_flags_only():
    env = runtime.worker_env({"XLA_FLAGS": "--before=1"})
    flags = env["XLA_FLAGS"].split()
    # the parent's flags are replaced: a unit runs the same computation everywhere
    assert flags == [TUNED, xla.SINGLE_THREAD]
    # flags only: XLA would silently ignore the flags after any other token
    assert all(f.startswith("--") for f in flags)
    off = runtime.worker_env({"OPTDRIVE_XLA_TUNING": "0"})
    assert off == {"XLA_FLAGS": xla.SINGLE_THREAD, "OPTDRIVE_XLA_TUNING": "0"}


def _python(code: str, **env):
    full = {k: v for k, v in os.environ.items() if k not in ("XLA_FLAGS", "OPTDRIVE_XLA_TUNING")}
    return subprocess.run(
        [sys.executable, "-c", code], env=full | env, capture_output=True, text=True, timeout=120
    )


@pytest.mark.slow  # a fresh interpreter per check
def test_import_tunes_and_llvm_accepts_the_option():
    # XLA exits the process on an LLVM option it does not know: compiling proves it is known
    code = (
        "import os, optdrive, jax, jax.numpy as jnp\n"
        "print(os.environ['XLA_FLAGS'])\n"
        "print(float(jax.jit(lambda x: jnp.maximum(x + 1.0, 0.0).sum())(jnp.ones((64, 32)))))"
    )
    out = _python(code)
    assert out.returncode == 0, out.stderr
    flags, value = out.stdout.split("\n")[:2]
    assert TUNED in flags.split()
    assert float(value) == 2.0 * 64 * 32


@pytest.mark.slow  # a fresh interpreter per check
def test_import_after_the_backend_started_warns():
    code = "import jax.numpy as jnp\njnp.ones(1).block_until_ready()\nimport optdrive\n"
    out = _python(code)
    assert out.returncode == 0, out.stderr
    assert "imported after JAX started its backend" in out.stderr
    quiet = _python(code, OPTDRIVE_XLA_TUNING="0")
    assert "imported after JAX started" not in quiet.stderr


@pytest.mark.slow  # a fresh interpreter per check
def test_no_module_starts_the_backend_on_import_and_the_check_sees_a_start():
    """Importing every module the commands and the workers use starts nothing; a jnp
    constant (once at module level in the simulator) does, and configure() then refuses
    to apply what XLA reads at the start. The probe leaves JAX's config as it was."""
    code = (
        "import jax, optdrive.cli, optdrive.experiments.sweep, optdrive.experiments.units\n"
        "import optdrive.train.run, optdrive.bench.sim, optdrive.bench.train\n"
        "import optdrive.bench.safety, optdrive.rollout, optdrive.viz.episode, optdrive.viz.plots\n"
        "from optdrive import runtime\n"
        "t = jax.config.jax_cpu_get_local_topology_timeout_minutes\n"
        "assert not runtime.backend_started()\n"
        "runtime.configure(host_devices=3)\n"
        "import jax.numpy as jnp\n"
        "x = jnp.array([1.0])\n"
        "assert runtime.backend_started() and jax.local_device_count() == 3\n"
        "assert jax.config.jax_cpu_get_local_topology_timeout_minutes == t\n"
        "runtime.configure(host_devices=2)\n"
    )
    out = _python(code)
    assert out.returncode == 1, out.stderr
    assert "BackendStartedError: JAX's backend started before optdrive could set" in out.stderr
    assert "host_devices=2" in out.stderr


def test_configure_names_a_bad_device_count():
    with pytest.raises(ValueError, match="host_devices=0"):
        runtime.configure(host_devices=0)


def test_clear_caches_empties_the_registered_caches():
    calls = []

    @runtime.cache(maxsize=2)
    def f(x):
        calls.append(x)
        return x

    f(1), f(1)
    runtime.clear_caches()
    f(1)
    assert calls == [1, 1]
