"""The reproduction end to end on the tiny budget: every report file, numbers that match the
figures, Ray equal to local, and a killed sweep that resumes without redoing a unit.

One setup (options) and the IDM/MOBIL ego keep it short; the units share one persistent
compilation cache, so only the first sweep compiles.
"""

import dataclasses
import json
import os
import signal
import sys
from pathlib import Path

import numpy as np
import psutil
import pytest

from optdrive.experiments import budget_sweep, reproduce, run_units
from optdrive.experiments.units import load_traces
from optdrive.rollout.metrics import ema
from tests.procs import popen, wait_until

pytestmark = pytest.mark.slow  # whole sweeps, several processes: minutes

FIGURES = (
    "training_steps",
    "training_wall",
    "overtaking",
    "density",
    "option_activity",
    "training_time",
)


def tiny():
    return dataclasses.replace(budget_sweep("tiny"), setups=("options",))


def quiet(*a):
    pass


@pytest.fixture(scope="session")
def cache():
    return os.environ["JAX_COMPILATION_CACHE_DIR"]  # the session's (tests/conftest.py)


@pytest.fixture(scope="session")
def local_sweep(tmp_path_factory, cache):
    out = tmp_path_factory.mktemp("sweep") / "local"
    data = reproduce(tiny(), out, executor="local", workers=2, compile_cache=cache, echo=quiet)
    return out, data


def test_every_report_file_is_written(local_sweep):
    out, data = local_sweep
    for f in ("report.md", "report.html", "results.json", "sweep.json"):
        assert (out / f).stat().st_size > 0, f
    for name in FIGURES:
        assert (out / "figures" / f"{name}.png").read_bytes()[:4] == b"\x89PNG", name
    import imageio.v3 as iio

    for policy in ("options", "idm"):
        frames = iio.imread(out / "gifs" / f"{policy}.gif", index=None)
        assert frames.shape[0] == 30 // 5  # overtaking_steps / gif_every
    md, page = (out / "report.md").read_text(), (out / "report.html").read_text()
    for row in data["claims"]:
        assert row["claim"] in md and row["verdict"] in ("holds", "does not hold", "not measured")
        assert row["claim"] in page and row["test"] in md  # says how it is judged
    from optdrive.experiments.claims import CHECKS

    assert len(data["claims"]) == len(CHECKS)
    assert json.loads((out / "results.json").read_text()) == data
    # every unit says where it ran (a sweep done in parts may use several machines)
    from optdrive.experiments.units import host

    assert {u["host"]["cpu"] for u in data["units"].values()} == {host()["cpu"]}
    assert f"| {host()['cpu']} |" in md


def test_results_match_the_figures_and_the_logs(local_sweep):
    out, data = local_sweep
    figs, tr, te = data["figures"], data["training"]["options"], data["tests"]
    # training curves: the EMA of the per-seed evaluation rewards, as logged in eval.csv
    from optdrive.train.logs import read_csv

    rows = read_csv(out / "train" / "options-g0" / "eval.csv")
    logged = [[r["reward_mean"] for r in rows if r["seed"] == s] for s in (0, 1)]
    np.testing.assert_allclose(tr["reward_mean"], logged)
    drawn = figs["training_steps"]["data"]["reward"]["options"]
    np.testing.assert_allclose(drawn, ema(np.asarray(logged), 0.1).mean(0))
    # overtaking and density panels draw the test numbers
    for p in ("options", "idm"):
        assert figs["overtaking"]["data"]["d"][p] == pytest.approx(te[p]["overtaking"]["d"])
        d = figs["density"]["data"]
        assert d["reward_mean"][p] == pytest.approx(te[p]["density"]["reward_mean"]["mean"])
        assert d["speed_mean"][p] == pytest.approx(te[p]["density"]["speed_mean"]["mean"])
    traces = load_traces(out / "tests" / "options.npz")
    assert te["options"]["overtaking"]["d"] == pytest.approx(traces["overtaking"].d[0].tolist())
    bars = figs["training_time"]["data"]["bars"]
    assert bars["options"] == pytest.approx(tr["train_wall_s"])
    act = figs["option_activity"]["data"]  # by slot: {slot: {policy: {option: share}}}
    slots = te["options"]["option_activity_slots"]
    for slot in ("longitudinal", "lateral"):
        assert act[slot]["options"] == pytest.approx(slots[slot])
    # one option at a time in this setup, held in both slots: the longitudinal ones and the
    # lane changes share every step, as the pooled shares do
    lon, lat = slots["longitudinal"], slots["lateral"]
    assert sum(lon.values()) + lat["lane_left"] + lat["lane_right"] == pytest.approx(1.0)
    assert sum(te["options"]["option_activity"].values()) == pytest.approx(1.0)


def _comparable(data):
    """results.json without what depends on the machine's speed or the executor."""
    d = json.loads(json.dumps(data))
    for k in ("machine", "executor", "invocation_wall_s", "sweep_wall_s", "units"):
        d.pop(k)
    for t in d["training"].values():
        t.pop("train_wall_s"), t.pop("train_wall_s_at")
    for k in ("training_wall", "training_time"):
        d["figures"].pop(k)
    return d


def test_ray_and_local_give_identical_results(local_sweep, cache, tmp_path):
    pytest.importorskip("ray")
    out, data = local_sweep
    ray_data = reproduce(
        tiny(), tmp_path / "ray", executor="ray", workers=2, compile_cache=cache, echo=quiet
    )
    assert _comparable(ray_data) == _comparable(data)
    for f in ("tests/options.npz", "tests/idm.npz", "train/options-g0/final.npz"):
        a, b = np.load(out / f), np.load(tmp_path / "ray" / f)
        assert a.files == b.files
        for k in a.files:
            np.testing.assert_array_equal(a[k], b[k], err_msg=f"{f}:{k}")


def _log(out: Path):
    return [json.loads(x) for x in (out / "units" / "log.jsonl").read_text().splitlines()]


def _reproduce(out: Path, cache: str, *flags: str, **kw):
    # local workers run with the flags of the fixture's: their programs come from the cache
    cmd = [sys.executable, "-m", "optdrive.cli", "reproduce", "--budget", "tiny",
           "--setups", "options", "--out", str(out), "--compile-cache", cache, *flags]  # fmt: skip
    return popen(cmd, env=os.environ | {"PYTHONUNBUFFERED": "1"}, **kw)


def _stops_alone_at_sigint(proc, output, command: str) -> None:
    """SIGINT to `proc` alone (not its process group, as `kill -INT PID` or a supervisor
    sends it) once its two workers run: it exits within 15 s, its workers with it."""
    try:
        workers = wait_until(lambda: len(_workers(proc)) >= 3 and _workers(proc), "workers")
        os.kill(proc.pid, signal.SIGINT)
        assert output.finish(timeout=15) == 130, output.text()
        assert output.stream("err")[-1].startswith(f"optdrive {command}: interrupted")
        _, alive = psutil.wait_procs(workers, timeout=15)  # what the parent left running
        assert not alive, alive
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)  # its own session: the workers too
            proc.wait()


@pytest.mark.parametrize("background", [False, True], ids=["terminal", "background-job"])
def test_sigint_to_the_parent_alone_stops_the_sweep_and_its_workers(tmp_path, cache, background):
    """From a terminal SIGINT is at its default; a shell without job control starts a
    background job with it ignored, which the command must take back (it did not stop
    in 90 s: the workers ignore SIGINT and the parent did too)."""
    out = tmp_path / "alone"
    proc, output = _reproduce(
        out, cache, "--workers", "2", start_new_session=True, background=background
    )
    log = out / "units" / "log.jsonl"
    wait_until(lambda: log.exists() and '"event": "start"' in log.read_text(), "a unit start")
    _stops_alone_at_sigint(proc, output, "reproduce")


def test_sigint_to_test_seeds_alone_stops_it_and_its_workers(local_sweep, tmp_path):
    import shutil

    out = tmp_path / "copy"
    shutil.copytree(local_sweep[0], out)
    # no compilation cache: the workers compile for many seconds, so none is done first
    cmd = [sys.executable, "-m", "optdrive.cli", "test-seeds", str(out), "--workers", "2"]
    env = os.environ | {"PYTHONUNBUFFERED": "1"}
    env.pop("JAX_COMPILATION_CACHE_DIR", None)
    proc, output = popen(cmd, env=env, start_new_session=True, background=True)
    output.wait_for(r"policies tested")
    _stops_alone_at_sigint(proc, output, "test-seeds")
    assert not list((out / "seeds").glob("*.json"))


def _workers(proc) -> list[psutil.Process]:
    return psutil.Process(proc.pid).children(recursive=True)


def test_an_interrupted_sweep_stops_now_and_resumes_without_redoing_finished_units(tmp_path, cache):
    """Ctrl-C: the sweep stops at once (the running unit is not waited for), its workers
    end, it prints one line with the command that resumes, and exits with code 130."""
    out = tmp_path / "killed"
    proc, output = _reproduce(out, cache, "--workers", "1")
    output.wait_for(r"done train-options-g0")  # the next unit is running now
    workers = _workers(proc)
    assert workers
    proc.send_signal(signal.SIGINT)
    assert output.finish() == 130, output.text()
    err = output.stream("err")
    assert err == [
        "optdrive reproduce: interrupted; finished units and checkpoints are kept; resume "
        f"with: optdrive reproduce --budget tiny --setups options --out {out} "
        f"--compile-cache {cache} --workers 1"
    ], output.text()
    _, alive = psutil.wait_procs(workers, timeout=60)
    assert not alive, alive
    done_before = {p.stem: p.stat().st_mtime_ns for p in (out / "units").glob("*.json")}
    # stopped, not waited for: the unit that was running did not finish
    assert set(done_before) == {"train-options-g0"}, done_before
    assert not (out / "results.json").exists()

    data = reproduce(tiny(), out, executor="local", workers=1, compile_cache=cache, echo=quiet)
    started_again = [
        e["unit"] for e in _log(out) if e["event"] == "start" and e["pid"] == os.getpid()
    ]
    all_units = {"train-options-g0", "test-options", "test-idm"}
    assert sorted(started_again) == sorted(all_units - set(done_before))
    for name, mtime in done_before.items():
        assert (out / "units" / f"{name}.json").stat().st_mtime_ns == mtime, name
    assert set(data["units"]) == all_units
    # once finished, a rerun starts nothing
    n_starts = sum(e["event"] == "start" for e in _log(out))
    run_units(tiny(), out, executor="inline", compile_cache=cache, echo=quiet)
    assert sum(e["event"] == "start" for e in _log(out)) == n_starts


def test_a_ctrl_c_while_two_workers_run_prints_only_the_resume_line(tmp_path, cache):
    """A worker stopped mid-training leaves nothing behind for the resource tracker to
    report (tensorboardX's queue left 'leaked semaphore objects' on stderr)."""
    out = tmp_path / "two"
    proc, output = _reproduce(out, cache, "--workers", "2")
    # the training unit's logs are open (its TensorBoard writer made), the other worker busy
    wait_until(lambda: list((out / "train" / "options-g0" / "tb").glob("events*")), "logs")
    proc.send_signal(signal.SIGINT)
    assert output.finish() == 130, output.text()
    err = output.stream("err")
    assert len(err) == 1 and err[0].startswith("optdrive reproduce: interrupted"), err


def test_the_workers_of_a_killed_sweep_die_with_it(tmp_path, cache):
    """SIGKILL leaves the parent no chance to clean up: the workers end on their own."""
    out = tmp_path / "sigkilled"
    proc, output = _reproduce(out, cache, "--workers", "2")
    output.wait_for(r"units done")
    # both workers have started their units once each wrote its first file
    wait_until(lambda: (out / "train" / "options-g0" / "config.json").exists(), "unit start")
    workers = wait_until(lambda: _workers(proc), "workers")
    proc.kill()
    proc.wait()
    _, alive = psutil.wait_procs(workers, timeout=60)
    assert not alive, alive


def test_resuming_another_sweep_is_refused_and_changes_nothing(local_sweep):
    out, _ = local_sweep
    before = (out / "sweep.json").read_bytes()
    other = dataclasses.replace(tiny(), train=tiny().train.replace(seeds=3))
    with pytest.raises(ValueError, match=r"train\.seeds \(sweep: 2, given: 3\)"):
        run_units(other, out, executor="inline", echo=quiet)
    assert (out / "sweep.json").read_bytes() == before


def test_the_selected_policy_ships_loads_and_drives_as_recorded(local_sweep, tmp_path, monkeypatch):
    """export_sweep writes the selected seed and evaluation; the shipped copy loads as a
    one-seed TrainedRun, reaches the scores recorded with it, drives a Gymnasium env, and the
    CLI evaluates it by name."""
    import gymnasium

    from optdrive import cli
    from optdrive.experiments.pretrained import export_sweep
    from optdrive.train import pretrained

    out, data = local_sweep
    metas = export_sweep(out, tmp_path)
    sel = data["training"]["options"]["selected"]
    m = metas["options"]
    assert m["seed"] == sel["seed"] and m["source"]["selected"]["episode"] == sel["episode"]
    assert m["source"]["budget"] == "tiny" and "trained_at_commit" in m["source"]
    assert pretrained.available(tmp_path) == ["options"]
    run = pretrained.load_pretrained("options", tmp_path)
    assert run.seeds == [0] and run.config.first_seed == sel["seed"]
    assert pretrained.record_scores(run) == m["scores"]
    assert m["scores"]["overtaking"]["collisions"] == 0
    with pytest.raises(ValueError, match="shipped policies are \\['options'\\]"):
        pretrained.load_pretrained("hybrid", tmp_path)

    cfg = run.config
    env = gymnasium.make(
        "optdrive/Highway-v0",
        mode=cfg.setup,
        road=cfg.sim.road,
        n_vehicles=cfg.sim.n_vehicles,
        params=run.env_params(),
    )
    obs, info = env.reset(seed=0)
    for _ in range(5):
        a = run.gym_action(obs, info["action_mask"])
        assert env.action_space.contains(a) and info["action_mask"][a]
        obs, _, term, trunc, info = env.step(a)
        assert not term

    monkeypatch.setattr(pretrained, "PRETRAINED_DIR", tmp_path)
    res = cli.evaluate(cli.Evaluate(pretrained="options", episodes=1, steps=50))
    assert res["run"] == "pretrained options" and res["seeds"] == [0]
    with pytest.raises(ValueError, match="exactly one"):
        cli.evaluate(cli.Evaluate(run=out, pretrained="options"))


def test_shipped_policies_drive_the_same_tests_and_are_reported_apart(
    local_sweep, tmp_path, monkeypatch
):
    """A sweep that also tests a shipped policy runs that unit after its setup's own test
    (and no training unit again); shipped here is the sweep's own selected options policy,
    so it drives the very same traces as test-options, and the report shows it in its own
    section, outside the claims."""
    import shutil

    from optdrive.experiments.pretrained import export_sweep
    from optdrive.experiments.units import load_sweep
    from optdrive.train import pretrained

    src, data = local_sweep
    export_sweep(src, tmp_path / "pretrained")
    monkeypatch.setattr(pretrained, "PRETRAINED_DIR", tmp_path / "pretrained")
    out = tmp_path / "with-shipped"
    shutil.copytree(src, out)
    sw = dataclasses.replace(load_sweep(src), shipped=("options",))
    (out / "sweep.json").write_text(sw.to_json())  # as if planned with it from the start
    (out / "units" / "test-options.json").unlink()  # redone: the shipped test waits for it
    trained = (out / "units" / "train-options-g0.json").stat().st_mtime_ns
    got = reproduce(sw, out, executor="inline", echo=quiet)

    assert (out / "units" / "train-options-g0.json").stat().st_mtime_ns == trained
    log = [json.loads(ln) for ln in (out / "units" / "log.jsonl").read_text().splitlines()]
    order = [(e["event"], e["unit"]) for e in log if e["unit"].endswith("options")]
    assert order[-4:] == [
        ("start", "test-options"),
        ("end", "test-options"),
        ("start", "test-shipped-options"),
        ("end", "test-shipped-options"),
    ]
    sh, own = got["shipped"]["options"], got["tests"]["options"]
    assert sh["overtaking"]["d"] == own["overtaking"]["d"]
    assert sh["overtaking"]["v"] == own["overtaking"]["v"]
    assert sh["density"]["reward_mean"] == own["density"]["reward_mean"]
    assert sh["meta"]["seed"] == data["training"]["options"]["selected"]["seed"]
    assert got["claims"] == data["claims"]  # the claims judge this run's policies only
    drawn = got["figures"]["shipped_density"]["data"]["reward_mean"]
    assert set(drawn) == {"options (shipped)", "idm"}
    assert (out / got["shipped"]["options"]["gif"]).stat().st_size > 0
    md = (out / "report.md").read_text()
    assert "## Shipped policies (paper budget, not trained by this run)" in md
    assert "| options (shipped) |" in md


def test_an_archive_keeps_what_the_report_needs_and_resumes_to_the_same_results(
    local_sweep, tmp_path
):
    """archive_sweep drops the checkpoints and every evaluation's params but the selected
    one and each seed's own pick; a sweep resumed from the archive runs no unit and
    reports the same numbers."""
    from optdrive.experiments.archive import archive_sweep
    from optdrive.experiments.seeds import own_picks

    src, data = local_sweep
    arc = tmp_path / "archive"
    got = archive_sweep(src, arc)
    assert got["left_out"] == [] and len(got["units"]) == len(tiny().units())
    assert list(arc.rglob("checkpoint.npz")) == [] and list(arc.rglob("tb")) == []
    assert list(arc.rglob("replay")) == []
    assert (src / "train" / "options-g0" / "checkpoint.npz").exists()  # the source is kept
    sel = data["training"]["options"]["selected"]["episode"]
    picks = {p["episode"] for p in own_picks(src, tiny(), "options").values()}
    assert sel in picks
    params = sorted(p.name for p in (arc / "train" / "options-g0" / "params").iterdir())
    assert params == [f"ep{e:04d}.npz" for e in sorted(picks)]
    with pytest.raises(ValueError, match="already exists"):
        archive_sweep(src, arc)

    log = (arc / "units" / "log.jsonl").read_text()
    again = reproduce(tiny(), arc, executor="inline", echo=quiet)
    assert (arc / "units" / "log.jsonl").read_text() == log  # no unit started
    for part in ("training", "tests", "claims"):
        assert again[part] == data[part], part
    # a redrawn report keeps the wall-clock of the invocation that ran the units
    assert again["invocation_wall_s"] == data["invocation_wall_s"] > 1.0


def test_every_seed_is_tested_on_the_selected_policys_episodes(local_sweep, cache, tmp_path):
    """optdrive test-seeds on the tiny sweep: every seed of the setup on the test units'
    episodes; the selected seed's numbers are its test unit's (the same keys and
    parameters: the same rewards, episode by episode), and IDM/MOBIL's too; a rerun runs
    nothing; the report adds an interval and a verdict over all seeds to every claim."""
    import shutil

    from optdrive.experiments import seeds
    from optdrive.experiments.report import redraw
    from optdrive.rollout.metrics import summary

    src, data = local_sweep
    out = tmp_path / "copy"  # the fixture's folder stays as the other tests read it
    shutil.copytree(src, out)
    files = seeds.run_test_seeds(out, workers=2, compile_cache=cache, echo=quiet)
    assert set(files) == {"idm", "options"}
    doc = json.loads((out / "seeds" / "options.json").read_text())
    sel = data["training"]["options"]["selected"]
    assert [s["seed"] for s in doc["seeds"]] == [0, 1]
    (mine,) = [s for s in doc["seeds"] if s["selected"]]
    assert mine["seed"] == sel["seed"] and mine["tested"]["episode"] == sel["episode"]
    assert all(s["own"] for s in doc["seeds"])  # a full run keeps every evaluation's params
    test = data["tests"]["options"]
    for k, stat in (("reward_mean", "mean"), ("reward_mean", "min"), ("reward_mean", "max"),
                    ("centre_offset", "mean"), ("right_lane_share", "mean")):  # fmt: skip
        got = [summary(x)[stat] for x in mine["density"][k]]
        # E = 2: both episodes, to the 9 digits seeds/*.json keeps (seeds.compact)
        np.testing.assert_allclose(got, test["density"][k][stat], rtol=1e-8, err_msg=k + stat)
    # the traces themselves: exactly what the test unit drove, as the file spells it
    assert mine["overtaking"]["v"] == seeds.compact(test["overtaking"]["v"])
    assert mine["overtaking"]["d"] == seeds.compact(test["overtaking"]["d"])
    assert mine["speed_change_share"] == seeds.compact(test["speed_change_share"])
    assert doc["check"]["equal"] and doc["check"]["seed"] == sel["seed"]
    idm = json.loads((out / "seeds" / "idm.json").read_text())
    assert idm["check"]["equal"]
    before = {p: p.stat().st_mtime_ns for p in (out / "seeds").iterdir()}
    seeds.run_test_seeds(out, workers=2, compile_cache=cache, echo=quiet)
    assert {p: p.stat().st_mtime_ns for p in (out / "seeds").iterdir()} == before

    got = redraw(out)
    assert got["seeds"]["options"]["n_seeds"] == 2
    for row, old in zip(got["claims"], data["claims"], strict=True):
        assert row["verdict_paper"] == old["verdict"] and "uncertainty" in row
    assert "## Every seed" in (out / "report.md").read_text()
