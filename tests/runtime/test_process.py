"""Workers die with their parent (optdrive.runtime.process): by the kernel's parent-death
signal on Linux, and by the watchdog thread where that is missing."""

import subprocess
import sys
import textwrap

import psutil
import pytest

from tests.procs import popen

# a parent that starts a worker (which asks to die with it), prints the worker's pid once
# the worker is ready, then waits forever
PARENT = """
import subprocess, sys
child = subprocess.Popen([sys.executable, "-c", sys.argv[1], str(__import__("os").getpid())],
                         stdout=subprocess.PIPE, text=True)
print(child.stdout.readline().strip(), flush=True)
child.wait()
"""
WORKER = """
import os, sys, threading, types
import optdrive.runtime.process as p
if {fallback}:  # as on a system without prctl: the watchdog alone
    p.sys, p.WATCH_S = types.SimpleNamespace(platform="other"), 0.1
p.die_with_parent(int(sys.argv[1]))
print(os.getpid(), flush=True)
threading.Event().wait()
"""


@pytest.mark.slow  # multi-process
@pytest.mark.parametrize("fallback", [False, True], ids=["pdeathsig", "watchdog"])
def test_a_worker_dies_when_its_parent_is_killed(fallback):
    worker = textwrap.dedent(WORKER.format(fallback=fallback))
    parent, output = popen([sys.executable, "-c", PARENT, worker])
    pid = int(output.wait_for(r"^\d+$", timeout=120))
    child = psutil.Process(pid)
    assert child.ppid() == parent.pid
    parent.kill()  # no chance to clean up
    parent.wait()
    gone, alive = psutil.wait_procs([child], timeout=60)
    assert not alive, alive


@pytest.mark.slow  # multi-process
def test_a_worker_ignores_ctrl_c():
    """A Ctrl-C reaches the whole process group; the sweep's parent stops its workers."""
    code = (
        "import os, signal, threading\n"
        "import optdrive.runtime.process as p\n"
        "p.die_with_parent(os.getppid())\n"
        "os.kill(os.getpid(), signal.SIGINT)\n"
        "print('still here', flush=True)\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0 and out.stdout == "still here\n", out.stderr


def test_a_command_that_inherits_ctrl_c_ignored_takes_it_back_while_it_runs():
    """A shell without job control starts `cmd &` with SIGINT ignored; `kill -INT PID` must
    still stop the command (its workers ignore SIGINT: the parent stops them)."""
    import signal

    from optdrive.runtime.process import Interrupt

    old = signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        with Interrupt("interrupted"):
            assert signal.getsignal(signal.SIGINT) is signal.default_int_handler
            with pytest.raises(KeyboardInterrupt):
                signal.raise_signal(signal.SIGINT)
        assert signal.getsignal(signal.SIGINT) is signal.SIG_IGN  # as it was, after
    finally:
        signal.signal(signal.SIGINT, old)
