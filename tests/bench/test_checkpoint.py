"""bench/checkpoint.py: the incremental checkpoint writes one period's rows, not the ring."""

import json

import pytest

from optdrive.bench.checkpoint import CheckpointBench, run_checkpoint_bench


def test_bench_checkpoint_prints_one_json_object_with_both_ways(capsys, tmp_path):
    cmd = CheckpointBench(
        setup="options", seeds=2, buffer_size=10_000, interval=100, dir=str(tmp_path), json=True
    )
    got = run_checkpoint_bench(cmd)
    printed = json.loads(capsys.readouterr().out.strip())
    assert printed == got and got["bench"] == "checkpoint"
    # the steady save writes the learner state and 100 of the 10,000 rows: a small part
    # of the whole state (learners and optimisers are ~0.5 MB of its ~11 MB here)
    assert got["incremental_written_bytes"] < 0.1 * got["whole_bytes"]
    # on disk: the ring once, plus the period that is partly overwritten
    assert got["whole_bytes"] < got["incremental_on_disk_bytes"] < 1.2 * got["whole_bytes"]
    assert list(tmp_path.iterdir()) == []  # its working folder is removed


def test_bench_checkpoint_names_a_bad_interval():
    with pytest.raises(ValueError, match="interval=5000: exceeds buffer_size=1000"):
        CheckpointBench(buffer_size=1000, interval=5000)
