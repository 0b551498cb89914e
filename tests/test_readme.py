"""The README's Python examples run as written (each in a fresh interpreter)."""

import importlib.util
import re
import subprocess
import sys
from pathlib import Path

import pytest

README = Path(__file__).resolve().parents[1] / "README.md"
BLOCKS = re.findall(r"^```python\n(.*?)^```", README.read_text(), flags=re.S | re.M)


def test_the_readme_has_its_examples():
    # the functional API, rollouts, Gymnasium, the vector env, training (at least)
    assert len(BLOCKS) >= 5
    assert any("make_train" in b for b in BLOCKS)


@pytest.mark.slow  # each block compiles its programs; the training one trains 3 min
@pytest.mark.parametrize("block", range(len(BLOCKS)))
def test_a_readme_example_runs(block, tmp_path):
    code = BLOCKS[block]
    if "stable_baselines3" in code and importlib.util.find_spec("stable_baselines3") is None:
        pytest.skip("needs the sb3 extra (pip install -e '.[sb3]')")
    done = subprocess.run(
        [sys.executable, "-c", code], cwd=tmp_path, capture_output=True, text=True, timeout=900
    )
    assert done.returncode == 0, f"README block {block}:\n{code}\n{done.stderr[-3000:]}"
    if "make_train" in code:  # a bare training call says it compiles and shows progress
        assert "compiling…" in done.stderr and "20/20" in done.stderr, done.stderr[-2000:]
