"""Report helpers that need no sweep: the wall-clock of a sweep done in parts, and a
report redrawn from a results.json alone."""

import json
from pathlib import Path

import pytest

from optdrive.experiments import claims as C
from optdrive.experiments.claims import claims
from optdrive.experiments.report import _nan, redraw, sweep_span


def test_a_sweep_in_parts_counts_each_invocation_not_the_time_between(tmp_path):
    log = tmp_path / "units" / "log.jsonl"
    log.parent.mkdir()
    events = [  # invocation 1 (pid 7): killed after 100 s; invocation 2 (pid 9) a day later
        {"event": "start", "unit": "a", "pid": 7, "time": 1000.0},
        {"event": "start", "unit": "b", "pid": 7, "time": 1001.0},
        {"event": "end", "unit": "a", "pid": 7, "time": 1100.0},
        {"event": "start", "unit": "b", "pid": 9, "time": 87_400.0},
        {"event": "end", "unit": "b", "pid": 9, "time": 87_650.0},
    ]
    log.write_text("".join(json.dumps(e) + "\n" for e in reversed(events)))  # any order
    assert sweep_span(tmp_path) == pytest.approx(100.0 + 250.0)


QUICK = Path(__file__).parents[2] / "docs" / "results" / "quick" / "results.json"


def test_a_report_redrawn_from_results_json_rejudges_the_claims_and_keeps_every_number(
    tmp_path,
):
    data = json.loads(QUICK.read_text())
    data["claims"] = [{"claim": "stale", "measured": "-", "verdict": "holds", "test": "-"}]
    (tmp_path / "results.json").write_text(json.dumps(data))
    out = redraw(tmp_path)
    again = json.loads((tmp_path / "results.json").read_text())
    assert [c["claim"] for c in again["claims"]] == [c["claim"] for c in claims(_nan(data))]
    assert again["claims"] == out["claims"] and len(again["claims"]) == len(C.CHECKS)
    kept = ("claims", "figures")
    assert {k: v for k, v in again.items() if k not in kept} == {
        k: v for k, v in data.items() if k not in kept
    }
    md = (tmp_path / "report.md").read_text()
    assert "stale" not in md and again["claims"][0]["measured"] in md
    assert all((tmp_path / f["file"]).stat().st_size > 0 for f in again["figures"].values())


def test_redraw_needs_a_results_json(tmp_path):
    with pytest.raises(ValueError, match="no results.json"):
        redraw(tmp_path)
