"""The training bench: alternating rounds, side-by-side pairs, and its arithmetic count
(XLA's cost analysis of the gradient steps)."""

import dataclasses
import json
import os
import sys

import pytest

from optdrive.agents.config import AgentConfig
from optdrive.agents.registry import make_learner
from optdrive.bench.train import update_flops_per_row

OBS = 66


def test_hybrid_counts_one_more_critic_forward_than_continuous():
    """P-DQN's extra work over STD3 is the online critic on s' (Algorithm 3's argmax):
    2 flops per multiply-add of a 67-64-32-4 forward, plus its three wider outputs in the
    other critic passes (a few %)."""
    cfg = AgentConfig()
    cont = update_flops_per_row(make_learner("continuous", cfg, OBS), cfg)
    hyb = update_flops_per_row(make_learner("hybrid", cfg, OBS), cfg)
    forward = 2 * ((OBS + 1) * 64 + 64 * 32 + 32 * 4)
    assert 1.0 < (hyb - cont) / forward < 1.2
    # the count is of every gradient step, not a fraction of one: a critic step alone
    # (forward and backward of two twins) is more than 3 forwards
    assert cont > 6 * forward


def test_delayed_actor_updates_are_averaged_over_their_stride():
    cfg = AgentConfig()
    every = dataclasses.replace(cfg, actor_stride=1, target_stride=1)
    delayed = update_flops_per_row(make_learner("continuous", cfg, OBS), cfg)
    each = update_flops_per_row(make_learner("continuous", every, OBS), every)
    assert each > delayed * 1.1
    # options have no actor: only the target averaging is delayed
    opts = update_flops_per_row(make_learner("options", cfg, OBS), cfg)
    assert opts == pytest.approx(
        update_flops_per_row(make_learner("options", every, OBS), every), rel=0.05
    )


def test_bench_train_all_alternates_rounds_and_reports_each_setups_best(monkeypatch, capsys):
    """'all' runs c o m h, h m o c, ...: a host that drifts over the run favours no setup."""
    import optdrive.bench.train as bt

    order, speed = (
        [],
        {"continuous": 5000.0, "options": 4600.0, "combined": 5200.0, "hybrid": 4500.0},
    )

    def fake(setup, cmd):
        order.append(setup)
        k = sum(s == setup for s in order)  # the second round of each setup is 10 % faster
        return {"setup": setup, "seed_steps_per_s": speed[setup] * (1 + 0.1 * (k - 1)),
                "peak_rss_mb": 100.0 * k, "cores": [0], "update_flops_per_row": 1.0}  # fmt: skip

    monkeypatch.setattr(bt, "_in_subprocess", fake)
    out = bt.run_train_bench(bt.TrainBench(rounds=3, json=True))
    s = list(bt.SETUPS)
    assert order == s + s[::-1] + s
    rows = {r["setup"]: r for r in out["results"]}
    assert rows["hybrid"]["seed_steps_per_s"] == pytest.approx(4500 * 1.2)
    assert rows["hybrid"]["rounds_seed_steps_per_s"] == pytest.approx([4500, 4950, 5400])
    assert rows["options"]["vs_continuous"] == pytest.approx(4600 / 5000)
    assert rows["combined"]["peak_rss_mb"] == 300.0
    assert json.loads(capsys.readouterr().out)["results"][0]["setup"] == "continuous"
    with pytest.raises(ValueError, match="rounds=0"):
        bt.run_train_bench(bt.TrainBench(rounds=0))


def test_bench_train_paired_takes_each_ratio_within_a_pair(monkeypatch, capsys):
    """--paired runs each option setup beside continuous, cores swapped every round, and
    divides speeds measured at the same time: a host that slows down between pairs (here
    by half) leaves the ratios as they are."""
    import optdrive.bench.train as bt

    calls, speed = (
        [],
        {"continuous": 5000.0, "options": 5500.0, "combined": 5000.0, "hybrid": 4600.0},
    )
    flops = {"continuous": 100.0, "options": 90.0, "combined": 95.0, "hybrid": 125.0}

    def fake(setups, cores, cmd):
        calls.append((setups, cores))
        slow = 0.5 ** (len(calls) - 1)
        return [{"setup": s, "seed_steps_per_s": speed[s] * slow, "peak_rss_mb": 10.0 * len(calls),
                 "cores": [c], "update_flops_per_row": flops[s]}
                for s, c in zip(setups, cores, strict=True)]  # fmt: skip

    monkeypatch.setattr(bt, "_pair_in_subprocesses", fake)
    monkeypatch.setattr(bt.os, "sched_getaffinity", lambda pid: {3, 5})
    out = bt.run_train_bench(bt.TrainBench(paired=True, json=True))
    assert calls == [(("continuous", s), cc) for s in bt.SETUPS[1:] for cc in ((3, 5), (5, 3))]
    rows = {r["setup"]: r for r in out["results"]}
    assert rows["hybrid"]["paired_ratios"] == pytest.approx([0.92, 0.92])
    assert rows["hybrid"]["vs_continuous"] == pytest.approx(0.92)
    assert rows["options"]["vs_continuous"] == pytest.approx(1.1)
    assert rows["continuous"]["seed_steps_per_s"] == 5000.0  # its fastest of six runs
    assert len(rows["continuous"]["rounds_seed_steps_per_s"]) == 6
    assert rows["hybrid"]["peak_rss_mb"] == 60.0 and out["mode"] == "paired"
    assert rows["hybrid"]["flops_vs_continuous"] == pytest.approx(0.8)
    assert json.loads(capsys.readouterr().out)["cores"] == [3, 5]
    with pytest.raises(ValueError, match="setup='hybrid'"):
        bt.run_train_bench(bt.TrainBench(setup="hybrid", paired=True))
    monkeypatch.setattr(bt.os, "sched_getaffinity", lambda pid: {0})
    with pytest.raises(ValueError, match="needs 2 cores"):
        bt.run_train_bench(bt.TrainBench(paired=True))


@pytest.mark.skipif(len(os.sched_getaffinity(0)) < 2, reason="needs two cores")
def test_bench_train_pair_runs_at_once_each_on_its_own_core(monkeypatch, tmp_path):
    """The two processes of a pair overlap in time and each runs on its core alone; one
    that writes much output is not held up until the other ends (a full pipe would)."""
    import optdrive.bench.train as bt

    # each child says it started, then waits for the other's word: a pair that ran one
    # after the other would never finish (the deadline turns that into an error)
    barrier = tmp_path
    child = (
        "import json, os, pathlib, sys, time; sys.stderr.write('x' * 2**20); "
        f"d = pathlib.Path({str(barrier)!r}); (d / sys.argv[1]).touch(); "
        "end = time.monotonic() + 120\n"
        "while len(list(d.iterdir())) < 2:\n"
        "    assert time.monotonic() < end, 'the other process did not run at the same time'\n"
        "    time.sleep(0.01)\n"
        "print(json.dumps({'results': [{'setup': sys.argv[1], 'seed_steps_per_s': 1.0, "
        "'peak_rss_mb': 1.0, 'affinity': sorted(os.sched_getaffinity(0))}]}))"
    )
    monkeypatch.setattr(bt, "_argv", lambda s, cmd, cores: [sys.executable, "-c", child, s])
    a, b = sorted(os.sched_getaffinity(0))[:2]
    got = bt._pair_in_subprocesses(("continuous", "hybrid"), (b, a), bt.TrainBench())
    assert [r["setup"] for r in got] == ["continuous", "hybrid"]
    assert [r["affinity"] for r in got] == [[b], [a]] and [r["cores"] for r in got] == [[b], [a]]
    fail = "import sys; print('boom', file=sys.stderr); raise SystemExit(3)"
    monkeypatch.setattr(
        bt,
        "_argv",
        lambda s, cmd, cores: [sys.executable, "-c", fail if s == "hybrid" else child, s],
    )
    with pytest.raises(RuntimeError, match="--setup hybrid failed:\nboom"):
        bt._pair_in_subprocesses(("continuous", "hybrid"), (a, b), bt.TrainBench())


@pytest.mark.slow  # compiles a training program
def test_fill_makes_the_gradient_steps_sample_the_whole_buffer():
    """--fill 1.0: the replay indices of the timed steps span every slot (as late in a long
    run), not only those the bench's episodes wrote; writing goes on after the fill."""
    import jax

    from optdrive.bench.train import with_fill
    from optdrive.train import TrainConfig, make_train

    cfg = TrainConfig(setup="options", seeds=2, episodes=2, episode_steps=100,
                      warmup_steps=100, buffer_size=4000)  # fmt: skip
    tr = make_train(cfg)
    ts = tr.init(jax.random.PRNGKey(0))
    full, half = with_fill(ts, 1.0), with_fill(ts, 0.5)
    assert full.seeds.buffer.size.tolist() == [4000, 4000]
    assert half.seeds.buffer.size.tolist() == [2000, 2000]
    assert half.seeds.buffer.ptr.tolist() == [2000, 2000]
    idx, _ = tr.update_draws(full.seeds.buffer, jax.random.split(jax.random.PRNGKey(1), 2))
    assert int(idx.max()) > 3000 and int(idx.min()) >= 0
    full, _ = tr.episode(full)
    assert full.seeds.buffer.size.tolist() == [4000, 4000]  # stays full
    assert full.seeds.buffer.ptr.tolist() == [100, 100]  # wrote slots 0..99 again


def test_an_interrupted_pair_leaves_no_child_running(monkeypatch, tmp_path):
    """If the second process of a pair cannot start, the first is killed, not orphaned."""
    import subprocess

    import psutil

    import optdrive.bench.train as bt
    from tests.procs import wait_until

    pidfile = tmp_path / "pid"
    child = f"import os, time; open({str(pidfile)!r}, 'w').write(str(os.getpid())); time.sleep(60)"
    monkeypatch.setattr(bt, "_argv", lambda s, cmd, cores: [sys.executable, "-c", child, s])
    real_popen = subprocess.Popen
    first = []

    def popen(argv, **kw):
        if argv[-1] == "hybrid":  # fails once the first child is surely running
            wait_until(lambda: pidfile.exists() and pidfile.read_text(), "the first child")
            raise OSError("cannot start the second child")
        first.append(real_popen(argv, **kw))
        return first[-1]

    monkeypatch.setattr(bt.subprocess, "Popen", popen)
    a = sorted(os.sched_getaffinity(0))[0]
    with pytest.raises(OSError, match="second child"):
        bt._pair_in_subprocesses(("continuous", "hybrid"), (a, a), bt.TrainBench())
    assert int(pidfile.read_text()) == first[0].pid
    # killed: it ends long before its 60 s sleep would
    assert first[0].wait(timeout=30) == -9
    with pytest.raises(psutil.NoSuchProcess):
        psutil.Process(first[0].pid)


def test_update_gflops_takes_the_env_steps_out_of_the_wall_clock():
    from optdrive.bench.train import update_gflops

    # 1e4 seed-steps in 3 s, of which the env steps at 1e4/s took 1 s: 2 s of updates of
    # 1e4 x 64 rows x 1e5 flop = 6.4e10 flop -> 32 GFLOP/s
    assert update_gflops(10_000, 3.0, 10_000.0, 64, 1e5) == pytest.approx(32.0)
    assert update_gflops(10_000, 0.9, 10_000.0, 64, 1e5) is None  # env took it all
