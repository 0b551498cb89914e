"""The command line: render writes a video and metrics; bench uses one device per core."""

import json
import os
import subprocess
import sys

import pytest

from optdrive.cli import main


def test_render_writes_gif_and_metrics(tmp_path, capsys):
    out = tmp_path / "ride.gif"
    main(["render", "--steps", "20", "--out", str(out), "--json"])
    metrics = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert out.exists() and out.stat().st_size > 1000
    assert metrics["steps"] == 20 and metrics["ego_collision"] == 0.0


def test_bad_input_is_one_clear_error(tmp_path, capsys):
    with pytest.raises(SystemExit) as e:
        main(["render", "--steps", "0", "--out", str(tmp_path / "x.gif")])
    assert e.value.code == 2 and "steps=0" in capsys.readouterr().err


@pytest.mark.skipif((os.cpu_count() or 1) < 2, reason="needs two cores")
def test_bench_sim_splits_the_batch_over_the_cores():
    """Regression: a module-level jnp array once started the JAX backend at import, before
    the CLI could ask for one host device per core."""
    cmd = [sys.executable, "-m", "optdrive.cli", "bench", "sim", "--batch", "4", "--steps", "2"]
    env = {k: v for k, v in os.environ.items() if k != "XLA_FLAGS"}
    res = subprocess.run(
        [*cmd, "--repeats", "1", "--json"],
        capture_output=True,
        text=True,
        env=env,
        check=True,
        timeout=300,
    )
    out = json.loads(res.stdout.strip().splitlines()[-1])
    assert out["devices_used"] == 2 and out["finite"]


@pytest.mark.parametrize("bench, many", [("sim", True), ("train", False), ("safety", False)])
def test_only_the_sim_bench_asks_for_a_device_per_core(bench, many, monkeypatch):
    """The training program runs slower on a pinned core beside a second host device."""
    import optdrive.cli as cli

    seen = []
    monkeypatch.delenv("XLA_FLAGS", raising=False)
    monkeypatch.setattr(cli, "_bench", lambda argv: seen.append(os.environ.get("XLA_FLAGS", "")))
    main(["bench", bench])
    assert seen and ("--xla_force_host_platform_device_count" in seen[0]) == many


TINY_TRAIN = [
    "--seeds", "2", "--episodes", "2", "--episode-steps", "40", "--warmup-steps", "40",
    "--buffer-size", "400", "--eval-every", "1", "--eval-episodes", "2", "--eval-steps", "20",
    "--n-vehicles", "20", "--density-min", "2", "--density-max", "3", "--batch-size", "16",
    "--no-progress",
]  # fmt: skip


def test_train_evaluate_render_a_run(tmp_path, capsys):
    out = tmp_path / "run"
    main(["train", "--setup", "options", "--out", str(out), *TINY_TRAIN])
    summary = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert summary["episodes"] == 2 and summary["env_steps_per_seed"] == 80
    for f in ("config.json", "episodes.csv", "eval.csv", "checkpoint.npz", "final.npz"):
        assert (out / f).exists(), f
    # resume with the run's own config, extended by one episode
    main(["train", "--out", str(out), "--resume", "--episodes", "3", "--no-progress"])
    assert json.loads(capsys.readouterr().out.strip().splitlines()[-1])["episodes"] == 3
    main(["evaluate", str(out), "--scenario", "overtaking", "--steps", "30", "--json"])
    ev = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert ev["seeds"] == [0, 1] and ev["mean"]["collisions"] == 0.0
    assert len(ev["per_seed"]["return"]) == 2
    gif = tmp_path / "policy.gif"
    main(["render", "--run", str(out), "--steps", "15", "--out", str(gif), "--json"])
    metrics = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert gif.stat().st_size > 1000 and metrics["steps"] == 15


def test_train_bad_input_names_the_field(tmp_path, capsys):
    with pytest.raises(SystemExit) as e:
        main(["train", "--out", str(tmp_path / "r"), "--warmup-steps", "10", "--no-progress"])
    assert e.value.code == 2 and "agent.batch_size=64" in capsys.readouterr().err
    with pytest.raises(SystemExit) as e:
        main(["train", "--out", str(tmp_path / "nothing"), "--resume"])
    assert e.value.code == 2 and "no run here" in capsys.readouterr().err
    assert not (tmp_path / "r").exists() and not (tmp_path / "nothing").exists()


@pytest.mark.parametrize(
    "args, message",
    [
        (["--seeds", "2", "--seed-groups", "3"], "seed_groups=3"),
        (["--address", "auto"], "only --executor ray takes an address"),
        (["--test-densities", "-1"], "test_densities"),
        (["--episodes", "0"], "episodes=0"),
    ],
)
def test_reproduce_bad_input_names_the_field_and_writes_nothing(tmp_path, capsys, args, message):
    out = tmp_path / "sweep"
    with pytest.raises(SystemExit) as e:
        main(["reproduce", "--budget", "tiny", "--out", str(out), *args])
    assert e.value.code == 2 and message in capsys.readouterr().err
    assert not out.exists()


def test_bench_train_all_alternates_rounds_and_reports_each_setups_best(monkeypatch, capsys):
    """'all' runs c o m h, h m o c, ...: a host that drifts over the run favours no setup."""
    import optdrive.bench_train as bt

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
    import optdrive.bench_train as bt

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
def test_bench_train_pair_runs_at_once_each_on_its_own_core(monkeypatch):
    """The two processes of a pair overlap in time and each runs on its core alone; one
    that writes much output is not held up until the other ends (a full pipe would)."""
    import optdrive.bench_train as bt

    child = (
        "import json, os, sys, time; sys.stderr.write('x' * 2**20); t = time.time(); "
        "time.sleep(1.0); "
        "print(json.dumps({'results': [{'setup': sys.argv[1], 'seed_steps_per_s': t, "
        "'peak_rss_mb': 1.0, 'affinity': sorted(os.sched_getaffinity(0))}]}))"
    )
    monkeypatch.setattr(bt, "_argv", lambda s, cmd, cores: [sys.executable, "-c", child, s])
    a, b = sorted(os.sched_getaffinity(0))[:2]
    got = bt._pair_in_subprocesses(("continuous", "hybrid"), (b, a), bt.TrainBench())
    assert [r["setup"] for r in got] == ["continuous", "hybrid"]
    assert [r["affinity"] for r in got] == [[b], [a]] and [r["cores"] for r in got] == [[b], [a]]
    assert abs(got[0]["seed_steps_per_s"] - got[1]["seed_steps_per_s"]) < 0.9  # overlapping
    fail = "import sys; print('boom', file=sys.stderr); raise SystemExit(3)"
    monkeypatch.setattr(
        bt,
        "_argv",
        lambda s, cmd, cores: [sys.executable, "-c", fail if s == "hybrid" else child, s],
    )
    with pytest.raises(RuntimeError, match="--setup hybrid failed:\nboom"):
        bt._pair_in_subprocesses(("continuous", "hybrid"), (a, b), bt.TrainBench())
