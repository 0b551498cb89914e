"""Processes: workers that die with their parent, and a Ctrl-C that always stops.

Workers: a worker's parent may die without cleaning up (SIGKILL, a crash, a test runner
that ends); its workers would train on for up to an hour, orphaned. On Linux the kernel
kills them (prctl PR_SET_PDEATHSIG); everywhere a watchdog thread ends a worker whose
parent is gone (the prctl request only covers the thread that started the worker, and a
parent that died before the request). Workers ignore SIGINT: a Ctrl-C in a terminal
reaches the whole process group, and the parent, which owns the sweep, stops them.

Ctrl-C: Python raises KeyboardInterrupt only when the main thread next runs Python code;
a long XLA call (an episode at the paper budget) can hold it for a while. A thread woken
by the signal itself (signal.set_wakeup_fd) ends the process after a grace period if the
main thread has not, printing the same one line. A command that inherits SIGINT ignored
(started with `&` by a shell without job control: a script, a supervisor) takes it back:
else `kill -INT PID` would do nothing, and the workers, which ignore it, would run on.

Short writes that must not be cut (a checkpoint's zip) hold a Ctrl-C until they end
(`ctrl_c_deferred`): a KeyboardInterrupt raised inside zipfile leaves it half-closed,
and the error its cleanup raises would replace the interrupt.
"""

from __future__ import annotations

import contextlib
import ctypes
import os
import signal
import sys
import threading
from typing import NoReturn

PR_SET_PDEATHSIG = 1  # linux/prctl.h
WATCH_S = 1.0  # how often the watchdog looks for the parent


def die_with_parent(parent: int) -> None:
    """End this process (SIGKILL) when process `parent` ends; ignore Ctrl-C."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    if sys.platform.startswith("linux"):
        try:
            libc = ctypes.CDLL(None, use_errno=True)
            libc.prctl(PR_SET_PDEATHSIG, int(signal.SIGKILL), 0, 0, 0)
        except (OSError, AttributeError):  # no libc prctl: the watchdog alone
            pass

    def watch():
        stop = threading.Event()
        while not stop.wait(WATCH_S):
            if os.getppid() != parent:  # re-parented: the parent is gone
                os.kill(os.getpid(), signal.SIGKILL)

    if os.getppid() != parent:
        os.kill(os.getpid(), signal.SIGKILL)
    threading.Thread(target=watch, name="optdrive-parent-watchdog", daemon=True).start()


@contextlib.contextmanager
def ctrl_c_deferred():
    """Run the with-block to its end through a Ctrl-C, then deliver the Ctrl-C to the
    handler that was there before (KeyboardInterrupt, as a rule). For writes of well
    under a second; Interrupt's watchdog (which reads the signal, not the handler) still
    ends a process that hangs in one. Off the main thread, where no signal arrives: a
    no-op."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    got: list[int] = []
    old = signal.signal(signal.SIGINT, lambda signum, frame: got.append(signum))
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, old)
        if got:
            signal.raise_signal(signal.SIGINT)


class Interrupt:
    """The Ctrl-C of a command, as a context manager around it: `say()` prints `message`
    once; a thread ends the process with code 130 if the main thread has not stopped
    within `grace_s` of the signal."""

    CODE = 130  # 128 + SIGINT, what shells report for a Ctrl-C

    def __init__(self, message: str, grace_s: float = 5.0):
        self.message, self.grace_s = message, grace_s
        self._lock = threading.Lock()
        self._said = False
        self._fds = None
        self._disarmed = threading.Event()
        self._ignored = False

    def say(self) -> None:
        with self._lock:
            if not self._said:
                self._said = True
                print(self.message, file=sys.stderr, flush=True)

    def exit(self, hard: bool) -> NoReturn:
        """Print the line and end with code 130. hard (this is the program's process, not
        a caller's): skip the interpreter's finalisation, which can crash (SIGSEGV) while
        XLA still runs a computation dispatched before the Ctrl-C. Every finally block has
        run by then (logs closed, workers stopped), and files are written atomically."""
        self.say()
        if hard:
            sys.stdout.flush()
            sys.stderr.flush()
            os._exit(self.CODE)
        raise SystemExit(self.CODE)

    def __enter__(self) -> Interrupt:
        if threading.current_thread() is not threading.main_thread():
            return self  # signals reach the main thread only
        self._ignored = signal.getsignal(signal.SIGINT) is signal.SIG_IGN
        if self._ignored:
            signal.signal(signal.SIGINT, signal.default_int_handler)
        r, w = os.pipe()
        os.set_blocking(w, False)
        self._old = signal.set_wakeup_fd(w, warn_on_full_buffer=False)
        self._fds = r, w
        threading.Thread(
            target=self._watch, args=(r,), name="optdrive-interrupt", daemon=True
        ).start()
        return self

    def _watch(self, r: int) -> None:
        while data := os.read(r, 64):  # b"": __exit__ closed the pipe
            if signal.SIGINT in data and not self._disarmed.wait(self.grace_s):
                self.say()
                os._exit(self.CODE)  # the workers die with this process
        os.close(r)

    def __exit__(self, *exc) -> None:
        # after a Ctrl-C the process is on its way out: the watcher stays armed, in case
        # its exit hangs (joining a worker pool's threads, say)
        if not self._said:
            self._disarmed.set()
        if self._fds is not None:
            signal.set_wakeup_fd(self._old)
            os.close(self._fds[1])
            self._fds = None
        if self._ignored:
            signal.signal(signal.SIGINT, signal.SIG_IGN)
            self._ignored = False
