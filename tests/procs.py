"""Waiting on processes the tests start: for a line of their output or a condition, each
with a deadline (generous: the deadline catches a hang, it does not time anything)."""

from __future__ import annotations

import queue
import re
import subprocess
import sys
import threading
import time

DEADLINE_S = 300.0


class Output:
    """A process's stdout and stderr, read line by line by two threads as it writes."""

    def __init__(self, proc: subprocess.Popen):
        self.proc, self.lines, self._q = proc, [], queue.Queue()
        self._readers = [
            threading.Thread(target=self._read, args=(f, name), daemon=True)
            for f, name in ((proc.stdout, "out"), (proc.stderr, "err"))
        ]
        for t in self._readers:
            t.start()

    def _read(self, f, name):
        for line in f:
            self._q.put((name, line.rstrip("\n")))
        self._q.put((name, None))

    def _take(self, timeout):
        name, line = self._q.get(timeout=timeout)
        if line is not None:
            self.lines.append((name, line))
        return name, line

    def wait_for(self, pattern: str, timeout: float = DEADLINE_S) -> str:
        """The first new line matching `pattern` (a regex); fails if the process ends or
        the deadline passes first."""
        end, closed = time.monotonic() + timeout, 0
        while True:
            try:
                _, line = self._take(max(end - time.monotonic(), 0.0))
            except queue.Empty:
                raise AssertionError(f"no line like {pattern!r} in time:\n{self.text()}") from None
            if line is None:
                closed += 1
                if closed == 2:
                    raise AssertionError(f"ended before a line like {pattern!r}:\n{self.text()}")
            elif re.search(pattern, line):
                return line

    def finish(self, timeout: float = DEADLINE_S) -> int:
        """Wait for the process to end and for all of its output; its exit code."""
        code = self.proc.wait(timeout)
        for t in self._readers:
            t.join(timeout)
        while not self._q.empty():
            self._take(0)
        return code

    def stream(self, name: str) -> list[str]:
        return [line for n, line in self.lines if n == name]

    def text(self) -> str:
        return "\n".join(f"{n}: {line}" for n, line in self.lines)


# A command started from a terminal gets Ctrl-C; one started by a shell in the background
# (`nohup ... &`, as CI may run the suite) inherits SIGINT ignored, and so would the
# commands the tests start. They get the terminal's default back, then exec the command
# (same process; exec keeps a default disposition).
AS_FROM_A_TERMINAL = (
    "import os, signal, sys; signal.signal(signal.SIGINT, signal.SIG_DFL); "
    "os.execvp(sys.argv[1], sys.argv[1:])"
)


# ... and as such a shell starts it: `cmd &` in a script, or a supervisor's child
AS_A_BACKGROUND_JOB = AS_FROM_A_TERMINAL.replace("SIG_DFL", "SIG_IGN")


def popen(argv, background: bool = False, **kw) -> tuple[subprocess.Popen, Output]:
    """Start argv as from a terminal (SIGINT at its default), or as a background job of a
    shell without job control (background: SIGINT inherited ignored)."""
    start = AS_A_BACKGROUND_JOB if background else AS_FROM_A_TERMINAL
    proc = subprocess.Popen(
        [sys.executable, "-c", start, *argv],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        bufsize=1,
        **kw,
    )
    return proc, Output(proc)


def wait_until(condition, what: str, timeout: float = DEADLINE_S, every: float = 0.05):
    """Poll `condition()` until it is true; fails naming `what` after `timeout` s."""
    end = time.monotonic() + timeout
    while not (value := condition()):
        if time.monotonic() > end:
            raise AssertionError(f"{what}: not within {timeout:.0f} s")
        time.sleep(every)
    return value
