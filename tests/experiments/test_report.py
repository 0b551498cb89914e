"""Report helpers that need no sweep: the wall-clock of a sweep done in parts."""

import json

import pytest

from optdrive.experiments.report import sweep_span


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
