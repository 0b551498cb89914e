"""Atomic writes (optdrive.runtime.files): a Ctrl-C in the middle of a write is held
until the file is complete and in place, then raised as usual."""

import subprocess
import sys
import textwrap

import pytest

# a write that is Ctrl-C'd half-way: without the hold, KeyboardInterrupt is raised right
# after the kill and the file never appears (inside a zip writer, its cleanup can raise
# its own error in place of the interrupt: what a CI run once hit)
WRITER = """
import os, signal, sys
from pathlib import Path
import numpy as np
from optdrive.runtime.files import write_synced

# as in a terminal: a shell that starts a command in the background without job control
# (CI's) leaves SIGINT ignored, and Python then installs no handler of its own
signal.signal(signal.SIGINT, signal.default_int_handler)
path = Path(sys.argv[1])
def write(f):
    {write}
try:
    write_synced(path, write)
except KeyboardInterrupt:
    print("interrupted after the write", flush=True)
print("still here", flush=True)
"""

RAW = 'f.write(b"a"); os.kill(os.getpid(), signal.SIGINT); f.write(b"b")'
# the interrupt lands inside numpy's zip writer, between two arrays
ZIP = (
    "np.savez(f, a=np.arange(3), b=type('A', (), {'__array__': lambda s, *a, **k: "
    "(os.kill(os.getpid(), signal.SIGINT), np.ones(2))[1]})())"
)


def _spawn(code, path):
    """Run the writer program `code` on `path` in a fresh interpreter."""
    out = subprocess.run(
        [sys.executable, "-c", textwrap.dedent(code), str(path)],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert out.returncode == 0, out.stderr
    return out


def _run(tmp_path, write):
    path = tmp_path / "out.bin"
    out = _spawn(WRITER.format(write=write), path)
    assert out.stdout.splitlines() == ["interrupted after the write", "still here"], out
    assert list(tmp_path.iterdir()) == [path]  # no temporary file left
    return path


def test_a_ctrl_c_mid_write_is_held_until_the_file_is_written(tmp_path):
    assert _run(tmp_path, RAW).read_bytes() == b"ab"


def test_a_ctrl_c_inside_a_zip_write_leaves_a_whole_npz(tmp_path):
    import numpy as np

    with np.load(_run(tmp_path, ZIP)) as z:
        assert z["a"].tolist() == [0, 1, 2] and z["b"].tolist() == [1.0, 1.0]


@pytest.mark.parametrize("write", [RAW, ZIP], ids=["raw", "zip"])
def test_without_the_hold_the_write_is_cut(tmp_path, write):
    """The check above can fail: the same write through atomic_path alone is cut."""
    code = WRITER.format(write=write).replace(
        "write_synced(path, write)",
        "from optdrive.runtime.files import atomic_path\n"
        "    with atomic_path(path) as tmp, open(tmp, 'wb') as f: write(f)",
    )
    out = _spawn(code, tmp_path / "out.bin")
    assert out.stdout.splitlines() == ["interrupted after the write", "still here"], out
    assert list(tmp_path.iterdir()) == []  # the interrupt cut it: no file, no temporary


def test_read_json_names_the_file_and_what_to_do(tmp_path):
    from optdrive.runtime.files import read_json

    good, bad = tmp_path / "good.json", tmp_path / "bad.json"
    good.write_text('{"a": [1, 2]}')
    bad.write_text('{"a": ')
    assert read_json(good) == {"a": [1, 2]}
    with pytest.raises(ValueError, match=r"bad\.json: unreadable unit result \(.*\); redo it"):
        read_json(bad, "unit result", "; redo it")
