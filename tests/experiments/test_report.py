"""Report helpers that need no sweep: the wall-clock of a sweep done in parts, a report
redrawn from a results.json alone, the option activity by slot and the EMA's lag."""

import html
import json
from pathlib import Path

import numpy as np
import pytest

from optdrive.experiments import claims as C
from optdrive.experiments import report as R
from optdrive.experiments.choices import CHOICES
from optdrive.experiments.claims import claims
from optdrive.experiments.report import _nan, redraw, sweep_span
from optdrive.options.core import LL, LR, VD, VI, E, M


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
    kept = ("claims", "choices", "figures")
    assert {k: v for k, v in again.items() if k not in kept} == {
        k: v for k, v in data.items() if k not in kept
    }
    md = (tmp_path / "report.md").read_text()
    assert "stale" not in md and again["claims"][0]["measured"] in md
    assert all((tmp_path / f["file"]).stat().st_size > 0 for f in again["figures"].values())
    page = (tmp_path / "report.html").read_text()
    for f in again["figures"].values():  # every figure drawn is in both reports
        assert f"]({f['file']})" in md and f'src="{f["file"]}"' in page
    for c in again["claims"]:  # the sentence each row reads, beside it
        assert f"| {c['claim']} | {c['paper']} |" in md
    assert [c["name"] for c in again["choices"]] == [c.name for c in CHOICES]
    for c in again["choices"]:
        assert f"| {c['name']} | {c['paper']} | {c['ours']} |" in md
        assert html.escape(c["why"]) in page


def test_redraw_needs_a_results_json(tmp_path):
    with pytest.raises(ValueError, match="no results.json"):
        redraw(tmp_path)


def test_the_option_activity_by_slot_counts_each_slot_apart():
    alive = np.array([1, 1, 1, 1, 0], bool)  # the last step is not counted
    # combined: both slots chosen apart; maintain in both at step 0
    lon, lat = np.array([M, VI, VI, E, VD]), np.array([M, LL, M, E, LR])
    s = R.option_slots(lon, lat, alive)
    assert s["longitudinal"] == {
        "emergency": 0.25,
        "maintain": 0.25,
        "vel_down": 0.0,
        "vel_up": 0.5,
    }
    assert s["lateral"] == {
        "emergency": 0.25,
        "maintain": 0.5,
        "lane_left": 0.25,
        "lane_right": 0.0,
    }
    # hybrid: no longitudinal option (-1); continuous: no option at all
    s = R.option_slots(np.full(5, -1), lat, alive)
    assert sum(s["longitudinal"].values()) == 0.0 and s["lateral"]["lane_left"] == 0.25
    assert R.option_slots(np.full(5, -1), np.full(5, -1), alive) == {}


def test_an_archive_without_the_record_by_slot_shows_the_pooled_shares_apart():
    pooled = {"emergency": 0.8, "maintain": 0.9, "vel_down": 0.1, "vel_up": 0.2}
    pooled |= {"lane_left": 0.05, "lane_right": 0.06}
    s = R.slot_shares({"option_activity": pooled})
    assert s["longitudinal"] == {"vel_down": 0.1, "vel_up": 0.2}  # only that slot holds them
    assert s["lateral"] == {"lane_left": 0.05, "lane_right": 0.06}
    assert s[R.POOLED_SLOT] == {"emergency": 0.8, "maintain": 0.9}  # either slot: as recorded
    assert R.slot_shares({"option_activity": pooled, "option_activity_slots": {"x": {}}}) == {
        "x": {}
    }
    assert R.slot_shares({"option_activity": {}}) == {}


def _folder_with_traces(tmp_path, lon, lat, alive):
    (tmp_path / "units").mkdir()
    (tmp_path / "tests").mkdir()
    (tmp_path / "units" / "test-combined.json").write_text(
        json.dumps({"traces": "tests/combined.npz"})
    )
    np.savez(
        tmp_path / "tests" / "combined.npz",
        **{"density/lon": lon, "density/lat": lat, "density/alive": alive},
    )


def test_a_redraw_counts_the_record_by_slot_from_the_traces_that_gave_its_numbers(tmp_path):
    lon, lat = np.array([[M, VI, VI, E]]), np.array([[M, LL, M, E]])
    alive = np.ones((1, 4), bool)
    _folder_with_traces(tmp_path, lon, lat, alive)
    pooled = R.M.option_activity(type("T", (), {"lon": lon, "lat": lat, "alive": alive}))
    data = {
        "tests": {"combined": {"option_activity": dict(pooled)}, "idm": {"option_activity": {}}}
    }
    assert R.add_option_slots(tmp_path, data) == ["combined"]
    assert data["tests"]["combined"]["option_activity_slots"] == R.option_slots(lon, lat, alive)
    assert "option_activity_slots" not in data["tests"]["idm"]
    other = {"tests": {"combined": {"option_activity": dict(pooled, maintain=0.1)}}}
    assert R.add_option_slots(tmp_path, other) == []  # not the traces these numbers came from
    assert "option_activity_slots" not in other["tests"]["combined"]


def test_the_ema_figure_states_its_lag():
    t = {"env_steps": [0, 50_000, 100_000, 150_000]}
    assert R.ema_lag(t) == pytest.approx((9.0, 450_000.0))
    assert "= 9 evaluations (4.5e5 environment steps here)" in R.ema_title({"hybrid": t})


def test_the_report_tables_reward_per_density_against_idm_and_explains_the_training_table(
    tmp_path,
):
    data = json.loads(QUICK.read_text())
    (tmp_path / "results.json").write_text(json.dumps(data))
    redraw(tmp_path)
    md = (tmp_path / "report.md").read_text()
    te = data["tests"]
    dens = te["idm"]["density"]["densities"]
    ref = te["idm"]["density"]["reward_mean"]["mean"]
    lo, hi, _ = C.training_range(data)
    assert (
        lo is not None
        and "| policy | " + " | ".join(f"{d:g}{'*' if lo <= d <= hi else ''}" for d in dens) in md
    )
    for p in data["training"]:
        m = te[p]["density"]["reward_mean"]["mean"]
        cells = [f"{R._fmt(a)} ({a - b:+.3f})" for a, b in zip(m, ref, strict=True)]
        assert f"| {p} | " + " | ".join(cells) + " |" in md, p
    assert "| IDM/MOBIL | " + " | ".join(R._fmt(r) for r in ref) + " |" in md
    assert "learned (greedy) and random master: the mean reward per step" in md


def test_the_report_says_in_words_which_policy_did_not_overtake(tmp_path):
    data = json.loads(QUICK.read_text())
    n = data["sweep"]["test_episodes"]
    said = f"made no lane change in any of the {n} overtaking episodes"

    def report_with(lane_changes: dict) -> str:
        for p, x in lane_changes.items():
            data["tests"][p]["overtaking"]["metrics"]["lane_changes"]["mean"] = x
        (tmp_path / "results.json").write_text(json.dumps(data))
        redraw(tmp_path)
        return (tmp_path / "report.md").read_text()

    # as measured: one of the quick run's policies stayed behind the slower vehicle
    lc = {p: t["overtaking"]["metrics"]["lane_changes"]["mean"] for p, t in data["tests"].items()}
    stayed = {p for p, x in lc.items() if x == 0}
    assert stayed == {"combined"}
    assert f"combined {said}: it did not overtake" in report_with({})
    assert f"combined and hybrid {said}: they did not overtake" in report_with({"hybrid": 0.0})
    assert f"options {said}: it did not overtake" in report_with(
        {"options": 0.0, "combined": 1.0, "hybrid": 2.0}
    )
    assert said not in report_with({"options": 0.5})


def test_density_bands_are_the_episodes_quartiles_else_the_seeds_range_and_say_so():
    assert R.quartiles([[0.0, 1.0, 2.0, 3.0, 4.0], [np.nan, 1.0]]) == {
        "q25": [1.0, 1.0],
        "q75": [3.0, 1.0],
    }
    series = {"mean": [0.5, 0.4], "min": [0.0, 0.0], "max": [1.0, 1.0]}
    tests = {
        "options": {"density": {"densities": [1.0, 2.0], "right_lane_share": dict(series)}},
        "hybrid": {"density": {"densities": [1.0, 2.0], "right_lane_share": dict(series)}},
        "idm": {"density": {"densities": [1.0, 2.0], "right_lane_share": dict(series)}},
    }
    tests["options"]["density"]["right_lane_share"] |= {"q25": [0.3, 0.2], "q75": [0.6, 0.5]}
    seeds = {"hybrid": {"seeds": [{"density": {"right_lane_share": v}} for v in
                                  ([0.45, 0.3], [0.55, 0.35], [0.5, 0.5])]}}  # fmt: skip
    bands = R.density_bands(tests, seeds)
    opt, hyb = bands["options"]["series"]["right_lane_share"], bands["hybrid"]["series"]
    assert (opt["lo"], opt["hi"]) == ([0.3, 0.2], [0.6, 0.5])  # not the 0..1 of min..max
    assert hyb["right_lane_share"] == {"mean": [0.5, 0.4], "lo": [0.45, 0.3], "hi": [0.55, 0.5]}
    assert "lo" not in bands["idm"]["series"]["right_lane_share"]
    kinds = {p: b["kind"] for p, b in bands.items()}
    assert kinds == {"options": "episodes", "hybrid": "seeds", "idm": "none"}
    text = R._band_caption({"bands": kinds}, seeds)
    assert "interquartile range of the test episodes" in text and "for options" in text
    assert "for hybrid the band spans the lowest to the highest of the 3 seeds' means" in text
    assert "no band for IDM/MOBIL" in text


def test_a_redraw_reads_the_traces_of_a_folder_given_relative(tmp_path, monkeypatch):
    """units/<unit>.json names its traces relative to the folder; a redraw of a folder
    given as a relative path read them at folder/folder/tests/... (the ablation's redraw)."""
    lon = np.array([[M]])
    (tmp_path / "run").mkdir()
    _folder_with_traces(tmp_path / "run", lon, lon, np.ones((1, 1), bool))
    monkeypatch.chdir(tmp_path)
    seen = []

    def fake_test_data(out, sweep, name, result):
        seen.append((out / result["traces"]).exists())
        return {"density": {"reward_mean": {"mean": [0.5], **{q: [0.5] for q in R.BAND}}}}

    monkeypatch.setattr(R, "test_data", fake_test_data)
    monkeypatch.setattr(R.Sweep, "from_dict", staticmethod(lambda d: None))
    data = {"sweep": {}, "tests": {"combined": {"density": {"reward_mean": {"mean": [0.5]}}}}}
    R.add_quartiles(Path("run"), data)
    assert seen == [True]
