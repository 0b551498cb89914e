"""The XLA:CPU tuning set on import (optdrive._xla)."""

import os
import subprocess
import sys
import warnings

from optdrive import _xla

TUNED = f"{_xla.FLAG}={_xla.LLVM_OPTIONS}"


def test_tuned_flags_come_first_and_keep_the_others():
    # first: XLA ignores the flags after a token that is not a flag
    assert _xla.tuned_flags("") == TUNED
    flags = _xla.tuned_flags("--xla_force_host_platform_device_count=2 not_a_flag=1")
    assert flags.split() == [TUNED, "--xla_force_host_platform_device_count=2", "not_a_flag=1"]


def test_tuned_flags_leave_users_llvm_options_alone():
    mine = "--xla_backend_extra_options=-some-llvm-option=1"
    assert _xla.tuned_flags(mine) == mine


def test_tune_cpu_opt_out_and_idempotent():
    env = {"OPTDRIVE_XLA_TUNING": "0", "XLA_FLAGS": "--a=1"}
    assert not _xla.tune_cpu(env)
    assert env["XLA_FLAGS"] == "--a=1"
    env = {"XLA_FLAGS": "--a=1"}
    assert _xla.tune_cpu(env) and _xla.tune_cpu(env)
    assert env["XLA_FLAGS"].split() == [TUNED, "--a=1"]


def _python(code: str, **env):
    full = {k: v for k, v in os.environ.items() if k not in ("XLA_FLAGS", "OPTDRIVE_XLA_TUNING")}
    return subprocess.run(
        [sys.executable, "-c", code], env=full | env, capture_output=True, text=True, timeout=120
    )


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


def test_import_after_the_backend_started_warns():
    code = "import jax.numpy as jnp\njnp.ones(1).block_until_ready()\nimport optdrive\n"
    out = _python(code)
    assert out.returncode == 0, out.stderr
    assert "imported after JAX started its backend" in out.stderr
    quiet = _python(code, OPTDRIVE_XLA_TUNING="0")
    assert "imported after JAX started" not in quiet.stderr


def test_local_sweep_workers_keep_the_tuning(monkeypatch):
    from optdrive.experiments import executors

    class NoCore:
        def get(self):
            return None  # no pinning

    monkeypatch.setenv("XLA_FLAGS", "--before=1")
    monkeypatch.delenv("OPTDRIVE_XLA_TUNING", raising=False)
    with warnings.catch_warnings():  # this process's backend may have started: irrelevant
        warnings.simplefilter("ignore", RuntimeWarning)
        executors._init_worker(NoCore())
    flags = os.environ["XLA_FLAGS"].split()
    assert flags[0] == TUNED
    assert flags[1:] == executors.WORKER_ENV["XLA_FLAGS"].split()
    # flags only: XLA would silently ignore the flags after any other token
    assert all(f.startswith("--") for f in flags)


def test_with_flag_keeps_a_flag_already_set():
    name = "--xla_force_host_platform_device_count"
    assert _xla.with_flag("--a=1", name, 2).split() == [f"{name}=2", "--a=1"]
    assert _xla.with_flag(f"--a=1 {name}=4", name, 2) == f"--a=1 {name}=4"
