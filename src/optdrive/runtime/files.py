"""Atomic file writes: write to a temporary name in the target's folder, then rename.

A reader (or a run that dies mid-write) never sees a half-written file: the target is
either the old file or the complete new one. Used for videos, checkpoints and run logs.
And the one way to read back a JSON file with an error that names it (`read_json`).
"""

from __future__ import annotations

import contextlib
import json
import os
import tempfile
from pathlib import Path

from optdrive.runtime.process import ctrl_c_deferred


@contextlib.contextmanager
def atomic_path(path, suffix: str = ""):
    """Yield a temporary path next to `path`; on success it replaces `path`.

    The file gets the usual permissions (0666 less the umask; mkstemp's are 0600). On an
    exception the temporary file is removed and `path` is left as it was.
    """
    path = Path(path)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=f".tmp{suffix}")
    os.close(fd)
    try:
        yield tmp
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(tmp, 0o666 & ~umask)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def write_synced(path, write, suffix: str = "") -> None:
    """write(file object) into `path` atomically, flushed to disk before the rename. A
    Ctrl-C meanwhile is held until the file is in place (checkpoints, logs, traces: a
    zip writer cut mid-way raises its own error in place of the interrupt)."""
    with ctrl_c_deferred(), atomic_path(path, suffix) as tmp, open(tmp, "wb") as f:
        write(f)
        f.flush()
        os.fsync(f.fileno())


def atomic_write_text(path, text: str) -> None:
    write_synced(path, lambda f: f.write(text.encode()))


def read_json(path, what: str = "", hint: str = ""):
    """The JSON document in `path`; a ValueError naming the file (and what it should be)
    where it does not parse, followed by `hint` (what to do about it)."""
    try:
        return json.loads(Path(path).read_text())
    except json.JSONDecodeError as e:
        raise ValueError(f"{path}: unreadable{' ' + what if what else ''} ({e}){hint}") from None
