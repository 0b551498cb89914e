"""Whether a resumed sweep's finished units ran on the code that runs now.

A sweep done in parts (one sitting each, possibly on other machines) mixes its units'
results into one report. That is only sound while the code that makes those results is
the same: every unit records the git commit it ran at (`code_commit`), and before
a sweep resumes, `stale_units` compares each one's commit with the source tree here over
`RESULT_CODE`, the packages whose changes change a unit's numbers.
"""

from __future__ import annotations

import subprocess
from pathlib import Path

RESULT_CODE = ("sim", "options", "agents", "rollout", "train")
"""Packages of optdrive (under src/optdrive) that a training unit's results come from.
A test unit's also come from experiments/drive.py and units.py, which are not checked:
experiments/ changes (scheduling, report) would otherwise refuse every resume."""


def _git(src: Path, *args: str) -> subprocess.CompletedProcess:
    return subprocess.run(
        ["git", "-C", str(src), *args], capture_output=True, text=True, timeout=30
    )


PACKAGE = Path(__file__).resolve().parents[1]  # src/optdrive


def code_commit(src: Path = PACKAGE) -> str | None:
    """The git commit of the source in `src` ('+dirty' with uncommitted changes to its
    tracked files), or None outside a git checkout: recorded with every unit."""
    try:
        head = _git(src, "rev-parse", "--short", "HEAD")
        dirty = _git(src, "status", "--porcelain", "-uno", "--", str(src))
    except (OSError, subprocess.SubprocessError):
        return None
    if head.returncode != 0 or dirty.returncode != 0:
        return None
    return head.stdout.strip() + ("+dirty" if dirty.stdout.strip() else "")


def changed_since(commit: str, src: Path = PACKAGE) -> list[str] | None:
    """Files of RESULT_CODE under `src` (paths relative to the repository) that differ
    between `commit` and the working tree, uncommitted changes included ([] if none);
    None when git cannot tell (no git, no checkout, or a commit it does not have)."""
    try:
        if _git(src, "cat-file", "-e", f"{commit}^{{commit}}").returncode != 0:
            return None
        res = _git(src, "diff", "--name-only", commit, "--", *(str(src / p) for p in RESULT_CODE))
    except (OSError, subprocess.SubprocessError):
        return None
    if res.returncode != 0:
        return None
    return [ln for ln in res.stdout.splitlines() if ln]


def stale_units(
    results: dict[str, dict | None], src: Path = PACKAGE
) -> tuple[dict[str, list[str]], list[str]]:
    """({unit: changed files} of finished units whose result code changed since their
    commit, [units whose commit cannot be checked]) over `results` ({unit name: its
    finished result or None}). A unit recorded at a commit with uncommitted changes
    ('+dirty') cannot be checked: what it ran is not in git."""
    stale, unknown, cache = {}, [], {}
    for name, res in results.items():
        if res is None:
            continue
        commit = res.get("commit") or ""
        if not commit or commit.endswith("+dirty"):
            unknown.append(name)
            continue
        if commit not in cache:
            cache[commit] = changed_since(commit, src)
        files = cache[commit]
        if files is None:
            unknown.append(name)
        elif files:
            stale[name] = files
    return stale, unknown


def check_finished_units(
    results: dict[str, dict | None], allow_change: bool, echo, src: Path = PACKAGE
) -> None:
    """Refuse to resume over finished units whose result code has changed (ValueError
    naming them, their commits and the files), unless `allow_change`; say which units
    could not be checked."""
    stale, unknown = stale_units(results, src)
    if unknown:
        echo(
            f"  note: cannot check the code of {len(unknown)} finished unit(s) against this "
            f"source (no commit, uncommitted changes, or no git): {', '.join(unknown)}"
        )
    if not stale:
        return
    lines = [
        f"{name} (at {results[name]['commit']}): {', '.join(files[:5])}"
        + (f" and {len(files) - 5} more" if len(files) > 5 else "")
        for name, files in stale.items()
    ]
    if allow_change:
        echo("  warning: resuming although the code changed since these units ran:")
        for ln in lines:
            echo(f"    {ln}")
        return
    raise ValueError(
        "finished units ran on other code than this source ("
        + "; ".join(lines)
        + "): their results would not match the units still to run. Start a new output "
        "folder, or pass --allow-code-change to resume anyway."
    )
