"""The reference scorecards shipped with the package: the IDM/MOBIL ego and the four
shipped drivers scored on each suite, printed beside every new score.

    optdrive score --write-reference --suite smoke
    optdrive score --write-reference --suite full

write `optdrive/benchmark/reference/<suite>.json`: {suite, suite_version, fingerprint,
task_fingerprints, commit, command, host, safety_layer, drivers: {name: {agent, tasks,
overall, wall_s}}}, each driver scored by `scoring.score` as `optdrive score` scores it.
A scorecard is stale for a task whose definition changed since it was written (its
fingerprint differs): the rows say so, and the tests fail until it is rewritten.
"""

from __future__ import annotations

import json
from pathlib import Path

from optdrive.benchmark import suite as suites
from optdrive.runtime.files import read_json

REFERENCE_DIR = Path(__file__).resolve().parent / "reference"
"""Where the shipped scorecards live."""
REFERENCE_DRIVERS = ("idm", "continuous", "options", "combined", "hybrid")
"""The reference drivers: the IDM/MOBIL ego, then the shipped policies in the paper's order."""


def reference_path(suite: str, root: Path | None = None) -> Path:
    return (REFERENCE_DIR if root is None else Path(root)) / f"{suite}.json"


def load_reference(suite: str, root: Path | None = None) -> dict | None:
    """The shipped scorecard of `suite`, None if there is none."""
    path = reference_path(suite, root)
    if not path.exists():
        return None
    return read_json(path, "reference scorecard")


def task_fingerprints(tasks) -> dict[str, str]:
    return {t.name: suites.fingerprint([t]) for t in tasks}


def reference_rows(suite: str, names, safety: bool = True, root: Path | None = None):
    """The reference drivers' figures on the tasks `names` of `suite` (their overall
    recomputed over those tasks), None without a scorecard: {suite_version, commit,
    safety_layer, stale (tasks whose definition changed since), drivers: {name: {agent,
    tasks, overall}}}."""
    from optdrive.benchmark.scoring import overall_figures

    ref = load_reference(suite, root)
    if ref is None:
        return None
    now = task_fingerprints(suites.select(suites.get_suite(suite), names))
    have = ref.get("task_fingerprints", {})
    stale = [n for n in names if have.get(n) != now.get(n)]
    if ref.get("suite_version") != suites.SUITE_VERSION:
        stale = list(names)
    drivers = {}
    for d, r in ref["drivers"].items():
        tasks = {n: r["tasks"][n] for n in names if n in r["tasks"]}
        if len(tasks) != len(names):
            continue
        drivers[d] = {
            "agent": r["agent"],
            "tasks": tasks,
            "overall": overall_figures(list(tasks.values())),
        }
    return {
        "suite_version": ref.get("suite_version"),
        "commit": ref.get("commit"),
        "safety_layer": ref.get("safety_layer", True),
        "stale": stale,
        "drivers": drivers,
    }


def write_reference(
    suite: str, out: Path | None = None, drivers=REFERENCE_DRIVERS, progress=None
) -> dict:
    """Score the reference drivers on `suite` and write its scorecard to `out` (default:
    the package's, reference_path(suite)). Returns what it wrote."""
    from optdrive.benchmark.scoring import score
    from optdrive.experiments.provenance import code_commit
    from optdrive.experiments.units import host
    from optdrive.runtime.files import atomic_write_text

    tasks = suites.get_suite(suite)
    rows = {}
    for d in drivers:
        s = score(d, suite, reference=False, progress=progress)
        rows[d] = {k: s[k] for k in ("agent", "tasks", "overall", "wall_s")}
    data = {
        "suite": suite,
        "suite_version": suites.SUITE_VERSION,
        "fingerprint": suites.fingerprint(tasks),
        "task_fingerprints": task_fingerprints(tasks),
        "commit": code_commit(),
        "command": f"optdrive score --write-reference --suite {suite}",
        "host": host(),
        "safety_layer": True,
        "drivers": rows,
    }
    path = reference_path(suite) if out is None else Path(out)
    path.parent.mkdir(parents=True, exist_ok=True)
    atomic_write_text(path, json.dumps(data, indent=1) + "\n")
    return data


__all__ = [
    "REFERENCE_DIR",
    "REFERENCE_DRIVERS",
    "load_reference",
    "reference_path",
    "reference_rows",
    "write_reference",
]
