"""A resumed sweep refuses finished units whose result code changed since they ran.

Checked on a small git repository laid out like the package (sim/, train/, experiments/).
"""

import shutil
import subprocess

import pytest

from optdrive.experiments.provenance import (
    RESULT_CODE,
    changed_since,
    check_finished_units,
    code_commit,
    stale_units,
)

pytestmark = pytest.mark.skipif(shutil.which("git") is None, reason="needs git")


def _git(repo, *args) -> str:
    return subprocess.run(
        ["git", "-C", str(repo), *args], capture_output=True, text=True, check=True
    ).stdout.strip()


@pytest.fixture
def repo(tmp_path):
    """A repository with a package folder src/pkg holding sim/ and experiments/; returns
    (package folder, first commit)."""
    pkg = tmp_path / "src" / "pkg"
    for sub in ("sim", "experiments"):
        (pkg / sub).mkdir(parents=True)
        (pkg / sub / "a.py").write_text("x = 1\n")
    _git(tmp_path, "init", "-q")
    _git(tmp_path, "add", ".")
    _git(tmp_path, "-c", "user.name=t", "-c", "user.email=t@t", "commit", "-qm", "one")
    return pkg, _git(tmp_path, "rev-parse", "--short", "HEAD")


def _commit(pkg, msg):
    root = pkg.parents[1]
    _git(root, "add", ".")
    _git(root, "-c", "user.name=t", "-c", "user.email=t@t", "commit", "-qm", msg)
    return _git(root, "rev-parse", "--short", "HEAD")


def test_only_changes_to_result_code_count(repo):
    pkg, first = repo
    assert "sim" in RESULT_CODE and "experiments" not in RESULT_CODE
    assert changed_since(first, pkg) == []
    (pkg / "experiments" / "a.py").write_text("x = 2\n")  # the report: not result code
    second = _commit(pkg, "report")
    assert changed_since(first, pkg) == []
    (pkg / "sim" / "a.py").write_text("x = 3\n")
    assert changed_since(first, pkg) == ["src/pkg/sim/a.py"]  # uncommitted counts too
    assert changed_since(second, pkg) == ["src/pkg/sim/a.py"]
    third = _commit(pkg, "sim")
    assert changed_since(third, pkg) == []
    assert changed_since("0123456789abcdef0123456789abcdef01234567", pkg) is None


def test_a_resume_over_units_of_other_code_is_refused_unless_allowed(repo):
    pkg, first = repo
    (pkg / "sim" / "a.py").write_text("x = 3\n")
    now = _commit(pkg, "sim")
    results = {
        "train-options-g0": {"commit": first},
        "train-options-g1": {"commit": now},
        "train-hybrid-g0": {"commit": now + "+dirty"},
        "test-idm": None,  # not finished: nothing to check
    }
    stale, unknown = stale_units(results, pkg)
    assert stale == {"train-options-g0": ["src/pkg/sim/a.py"]}
    assert unknown == ["train-hybrid-g0"]
    said = []
    with pytest.raises(ValueError, match=rf"train-options-g0 \(at {first}\): src/pkg/sim/a.py"):
        check_finished_units(results, False, said.append, pkg)
    assert any("cannot check" in s and "train-hybrid-g0" in s for s in said)
    said.clear()
    check_finished_units(results, True, said.append, pkg)
    assert any("warning" in s for s in said) and any("train-options-g0" in s for s in said)
    check_finished_units({"train-options-g1": {"commit": now}}, False, said.append, pkg)


def test_the_commit_recorded_says_when_the_tree_had_uncommitted_changes(repo, tmp_path):
    pkg, first = repo
    assert code_commit(pkg) == first
    (pkg / "sim" / "new.py").write_text("y = 1\n")  # untracked: not part of what ran
    assert code_commit(pkg) == first
    (pkg / "experiments" / "a.py").write_text("x = 5\n")
    assert code_commit(pkg) == first + "+dirty"
    assert code_commit(tmp_path.parent) is None  # not a checkout
