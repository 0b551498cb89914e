"""research.lane_change_cuts: a cut lane change found in a trace, and a tiny replay."""

import json
from types import SimpleNamespace

import numpy as np
import pytest

from optdrive.options.core import LL, LR, REASON_NAMES, M
from optdrive.sim import SimConfig
from optdrive.sim.road import make_road
from research.diagnose import REASONS
from research.lane_change_cuts import cut_changes, main

UNSAFE = REASON_NAMES.index("unsafe")


def test_a_change_cut_on_the_way_with_its_hold_and_what_was_open():
    """Lane 0 -> 1: lane_left runs at steps 5-8 and ends unsafe at 8 (a vehicle beside),
    the ego holds its offset with maintain at 9-12 (the option back open from 11), then a
    second lane_left arrives at step 16."""
    cfg = SimConfig()
    road, dt = make_road(cfg), cfg.dt
    c0, c1 = float(road.lane_center(0)), float(road.lane_center(1))
    T = 30
    d = np.full(T, c1)
    d[:5] = c0
    d[5:9] = c0 + 0.4 * np.arange(1, 5)
    d[9:13] = c0 + 1.6
    d[13:17] = np.linspace(c0 + 1.6, c1, 5)[1:]
    lat = np.full(T, M)
    lat[5:9] = lat[13:17] = LL
    reasons = np.zeros((T, 2), np.int32)
    reasons[8, 1] = UNSAFE
    why = np.zeros((T, 2), np.int32)  # lane_left, lane_right: open
    why[8:11, 0] = REASONS.index("beside_now")
    why[9:11, 1] = REASONS.index("on_the_way")
    first = np.zeros(T, bool)
    first[0] = True
    tr = SimpleNamespace(
        d=d[None], lat=lat[None], reasons=reasons[None], probe={"why": why[None]},
        alive=np.ones((1, T), bool), first=first[None],
    )  # fmt: skip
    (row,) = cut_changes(tr, road, dt, 12.0)
    assert (row["density"], row["episode"], row["start"], row["cuts"]) == (12.0, 0, 5, 1)
    assert row["time_s"] == pytest.approx(1.2)
    assert row["offset_at_cut_m"] == pytest.approx(1.6, abs=1e-5)
    assert row["closed_by"] == "beside_now"
    assert row["hold_s"] == pytest.approx(0.4)
    assert row["onward_open"] == 0.5 and row["back_open"] == 0.5
    assert row["back_option"] == LR and row["force_at"] == 11
    assert row["chosen"] == {"maintain": 1.0}


@pytest.mark.slow  # compiles the shipped options policy's replay at the paper's densities
def test_a_tiny_replay_writes_its_tables_and_summarises_them_again(tmp_path):
    args = ["options", "--densities", "3", "--episodes", "1", "--steps", "120"]
    res = main([*args, "--out", str(tmp_path)])
    (s,) = res["summaries"]
    on_disk = json.loads((tmp_path / "cuts.json").read_text())
    assert on_disk == json.loads(json.dumps(res))
    assert s["setup"] == "options" and s["cut"] == len(res["changes"]["options"]) <= s["changes"]
    assert s["changes"] > 0  # the shipped policy changes lanes at 3 within 12 s
    assert all(r["density"] == 3.0 and r["episode"] == 0 for r in res["changes"]["options"])
    assert f"| options | {s['changes']} | {s['cut']} |" in (tmp_path / "cuts.md").read_text()
    again = main(["--summarise", "--out", str(tmp_path)])
    assert again["summaries"] == on_disk["summaries"]
