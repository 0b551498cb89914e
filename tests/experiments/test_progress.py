"""The sweep's progress view, read off a run folder as the workers write it."""

import dataclasses
import io
import json
import os

import pytest

from optdrive.experiments import budget_sweep
from optdrive.experiments.progress import Display, Status, duration, training_eta, unit_status
from optdrive.experiments.units import run_dir, started_marker
from optdrive.train.logs import EPISODE_FIELDS, EVAL_FIELDS, CsvLog


def sweep():
    return dataclasses.replace(budget_sweep("tiny"), setups=("options",))


def unit(sw, kind="train"):
    return next(u for u in sw.units() if u.kind == kind)


def test_a_unit_goes_queued_compiling_training(tmp_path):
    sw = sweep()
    u = unit(sw)
    assert unit_status(tmp_path, sw, u).state == "queued"
    d = run_dir(tmp_path, u.setup, u.group)
    d.mkdir(parents=True)
    (d / "config.json").write_text(json.dumps({}))
    ep, ev = CsvLog(d / "episodes.csv", EPISODE_FIELDS), CsvLog(d / "eval.csv", EVAL_FIELDS)
    assert unit_status(tmp_path, sw, u).state == "compiling"
    seeds = len(sw.group_seeds(u.group))
    # 2 of 3 episodes of 40 steps: the first 14 s (it compiles), the second 4 s;
    # evaluations after episode 0 and 2
    ev.write([{"episode": 0, "seed": s, "reward_mean": 0.5} for s in range(seeds)])
    ep.write([{"episode": 1, "seed": s, "env_steps": 40, "wall_s": 14.0} for s in range(seeds)])
    s = unit_status(tmp_path, sw, u)
    # the first episode compiles: no speed or ETA from it
    assert s.seed_steps_per_s is None and s.eta_s is None
    ep.write([{"episode": 2, "seed": s, "env_steps": 80, "wall_s": 18.0} for s in range(seeds)])
    ev.write([{"episode": 2, "seed": s, "reward_mean": 0.6 + 0.2 * s} for s in range(seeds)])
    s = unit_status(tmp_path, sw, u)
    assert (s.state, s.episodes, s.total) == ("training", 2, sw.train.episodes)
    assert s.seed_steps_per_s == pytest.approx(seeds * 40 / 4.0)  # the pace after compiling
    assert s.eval_score == pytest.approx(0.6 + 0.1 * (seeds - 1))
    assert s.eta_s == pytest.approx(4.0 * (sw.train.episodes - 2))
    assert "2/3 episodes" in s.text() and "ETA" in s.text()
    ep.close(), ev.close()


def test_a_test_unit_is_queued_until_a_worker_starts_it(tmp_path):
    sw = sweep()
    t = unit(sw, "test")
    assert unit_status(tmp_path, sw, t).state == "queued"
    m = started_marker(tmp_path, t)
    m.parent.mkdir(parents=True)
    m.write_text("{}")
    assert unit_status(tmp_path, sw, t).state == "testing"
    # a marker older than this invocation is a killed invocation's: still queued
    os.utime(m, (1000.0, 1000.0))
    assert unit_status(tmp_path, sw, t, since=2000.0).state == "queued"
    assert unit_status(tmp_path, sw, t, since=500.0).state == "testing"


def test_a_test_unit_shows_its_phase_and_episodes(tmp_path):
    """A test unit writes its phase and the episodes of the phases done of its total; the
    view shows them (not a bare 'testing' for minutes)."""
    from optdrive.experiments.units import UnitProgress, episodes_of_test

    sw = sweep()
    t = unit(sw, "test")
    m = started_marker(tmp_path, t)
    m.parent.mkdir(parents=True)
    m.write_text("{}")
    assert unit_status(tmp_path, sw, t).text() == "testing"  # before its first phase
    total = episodes_of_test(sw, t)
    n, d = sw.test_episodes, len(sw.test_densities)
    assert total == n * (1 + d) + 2 * n  # overtaking, densities, greedy and random masters
    p = UnitProgress(tmp_path, t, total)
    p.phase("overtaking", n)
    p.phase("densities", n * d)
    s = unit_status(tmp_path, sw, t)
    assert (s.state, s.phase, s.episodes, s.total) == ("testing", "densities", n, total)
    assert s.text() == f"testing: densities, {n}/{total} episodes"
    # an older invocation's progress does not count
    os.utime(p.path, (1000.0, 1000.0))
    assert unit_status(tmp_path, sw, t, since=500.0).phase == "densities"
    assert unit_status(tmp_path, sw, t, since=2000.0).text() == "testing"
    idm = next(u for u in sw.units() if u.setup == "idm")
    assert episodes_of_test(sw, idm) == n * (1 + d)


def test_training_eta_counts_running_and_queued_units_over_the_workers():
    running = {"a": Status("training", 10, 30, eta_s=40.0), "t": Status("testing")}
    # a: 20 episodes left at 2 s each; one queued unit of 30 episodes; two workers
    assert training_eta(running, 1, 30, 2) == pytest.approx((20 + 30) * 2.0 / 2)
    assert training_eta({"c": Status("compiling", total=30)}, 0, 30, 1) is None


def test_duration_reads_well():
    assert [duration(s) for s in (5, 600, 7200)] == ["5 s", "10 min", "2.0 h"]


def test_plain_lines_off_a_terminal_on_change_and_every_so_often():
    lines = []
    view = Display(3, 0, lines.append, io.StringIO(), every_s=3600)
    view.update({"u": Status("compiling", total=3)}, None)
    view.update({"u": Status("compiling", total=3)}, None)  # no change: quiet
    view.update({"u": Status("training", 1, 3, eta_s=20.0)}, 30.0)
    view.update({"q": Status("queued")}, None)  # queued units say nothing
    assert lines == [
        "  u: compiling",
        "  u: 1/3 episodes, ETA 20 s",
        "  training ends in about 30 s",
    ]


def test_plain_lines_say_once_when_training_is_done_and_test_phases_as_they_change():
    lines = []
    view = Display(3, 1, lines.append, io.StringIO(), every_s=3600)
    view.update({"t": Status("testing", 0, 30, phase="overtaking")}, None, training_done=True)
    view.update({"t": Status("testing", 0, 30, phase="overtaking")}, None, training_done=True)
    view.update({"t": Status("testing", 10, 30, phase="densities")}, None, training_done=True)
    assert lines == [
        "  t: testing: overtaking, 0/30 episodes",
        "  training done; testing t",
        "  t: testing: densities, 10/30 episodes",
    ]


class Tty(io.StringIO):
    def isatty(self):
        return True


def test_the_units_bar_drops_the_eta_once_training_is_done():
    view = Display(3, 0, print, Tty())
    view.update({"u": Status("training", 2, 3, eta_s=1.0)}, 1.0)
    assert "training ends in about 1 s" in str(view.top)
    view.update({"t": Status("testing", 0, 30, phase="overtaking")}, None, training_done=True)
    assert "training ends" not in str(view.top) and "training done; testing t" in str(view.top)
    view.update({"c": Status("compiling", total=3)}, None)  # no pace yet: no stale ETA
    assert "training" not in str(view.top)
    view.close()


def test_a_test_units_bar_counts_its_episodes_and_names_its_phase():
    tty = Tty()
    view = Display(3, 0, print, tty)
    view.update({"test-x": Status("testing", 10, 30, phase="densities")}, None, True)
    line = str(view.bars["test-x"])
    assert line.startswith("test-x: 10/30 ep [") and line.endswith(", testing: densities]")
    assert "ep/s" not in line  # a phase at a time: no rate
    view.close()


def test_a_new_bar_takes_a_free_line_not_a_running_units():
    """Bars on one line overwrite each other's ends (`testing]ng]`)."""
    view = Display(4, 0, print, Tty())
    view.update({"a": Status("compiling"), "b": Status("compiling")}, None)
    view.update({"b": Status("compiling"), "c": Status("testing")}, None)  # a ended
    assert view.positions == {"b": 2, "c": 1}
    view.update({"b": Status("compiling"), "c": Status("testing"), "d": Status("testing")}, None)
    assert sorted(view.positions.values()) == [1, 2, 3]
    view.close()


def test_live_bars_on_a_terminal():
    lines, tty = [], Tty()
    view = Display(3, 1, lines.append, tty)
    view.update({"u": Status("training", 2, 3, seed_steps_per_s=100.0)}, 60.0)
    view.say("  done x")
    view.unit_done()
    view.update({}, None)  # u ended: its bar goes
    view.close()
    assert lines == ["  done x"] and "100 seed-steps/s" in tty.getvalue()
    assert "2/3" in tty.getvalue() and "units" in tty.getvalue()


def test_wall_pace_counts_evaluations_and_checkpoints_once_a_period_was_watched():
    from optdrive.experiments.progress import WallPace

    sw = sweep()
    sw = dataclasses.replace(sw, train=sw.train.replace(eval_every=10, checkpoint_every=5))
    pace = WallPace(sw)
    assert pace.span == 10  # one evaluation period (PACE_EPISODES is 10 too)
    # the episodes.csv pace: 1 s per episode; 290 of 300 left
    csv = Status("training", episodes=10, total=300, eta_s=290.0)
    assert pace.observe("u", csv, now=100.0) == csv  # nothing watched yet
    # episodes 11-19 at 1 s each, then episode 20 after an evaluation and a checkpoint (6 s)
    for e in range(11, 20):
        assert pace.observe("u", dataclasses.replace(csv, episodes=e), 100.0 + e - 10).eta_s
    s = pace.observe("u", dataclasses.replace(csv, episodes=20, eta_s=280.0), now=115.0)
    assert s.eta_s == pytest.approx(1.5 * 280)  # 15 s for 10 episodes, not 10
    # a poll that sees no new episode keeps the pace; other states pass through
    assert (
        pace.observe("u", dataclasses.replace(csv, episodes=20, eta_s=280.0), 116.0).eta_s
        == s.eta_s
    )
    q = Status("queued", total=300)
    assert pace.observe("v", q, 0.0) is q
