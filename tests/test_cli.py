"""The command line: render writes a video and metrics; bench uses one device per core."""

import json
import os
import signal
import subprocess
import sys

import pytest

from optdrive.cli import main
from tests.procs import popen, wait_until


@pytest.mark.slow  # compiles a rollout and renders a GIF
def test_render_writes_gif_and_metrics(tmp_path, capsys):
    out = tmp_path / "ride.gif"
    main(["render", "--steps", "20", "--out", str(out), "--json"])
    metrics = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert out.exists() and out.stat().st_size > 1000
    assert metrics["steps"] == 20 and metrics["collisions"] == 0


def test_bad_input_is_one_clear_error(tmp_path, capsys):
    with pytest.raises(SystemExit) as e:
        main(["render", "--steps", "0", "--out", str(tmp_path / "x.gif")])
    assert e.value.code == 2 and "steps=0" in capsys.readouterr().err


def test_help_lists_every_command_with_what_it_does(capsys):
    from optdrive.cli import COMMANDS

    with pytest.raises(SystemExit) as e:
        main(["--help"])
    out = capsys.readouterr().out
    assert e.value.code == 0
    for name, what in COMMANDS.items():
        assert any(line.split()[:1] == [name] and what in line for line in out.splitlines())
    with pytest.raises(SystemExit) as e:
        main([])  # a usage error: the same list, on stderr
    assert e.value.code == 2 and "export-pretrained" in capsys.readouterr().err


@pytest.mark.parametrize("cmd", ["reproduce", "report", "test-seeds", "ablate", "train",
                                 "evaluate", "render", "archive", "export-pretrained"])  # fmt: skip
def test_every_listed_command_has_its_help(cmd, capsys):
    with pytest.raises(SystemExit) as e:
        main([cmd, "--help"])
    assert e.value.code == 0 and f"optdrive {cmd}" in capsys.readouterr().out


def test_bench_help_lists_the_benches_and_exits_0(capsys):
    from optdrive.cli import BENCHES

    with pytest.raises(SystemExit) as e:
        main(["bench", "--help"])
    out = capsys.readouterr().out
    assert e.value.code == 0 and all(f"  {b}" in out for b in BENCHES), out
    for argv, says in ((["bench"], "usage: optdrive bench"), (["bench", "gpu"], "'gpu'")):
        with pytest.raises(SystemExit) as e:
            main(argv)
        assert e.value.code == 2 and says in capsys.readouterr().err


def test_export_pretrained_needs_a_destination_or_into_package(tmp_path, capsys):
    """Without --dest it once replaced the policies shipped in the package."""
    from optdrive.train.pretrained import PRETRAINED_DIR

    before = {p: p.stat().st_mtime_ns for p in PRETRAINED_DIR.rglob("*")}
    for extra, says in (([], "dest: give --dest DIR, or --into-package"),
                        (["--dest", str(PRETRAINED_DIR)], "add --into-package")):  # fmt: skip
        with pytest.raises(SystemExit) as e:
            main(["export-pretrained", "--sweep", str(tmp_path / "none"), *extra])
        assert e.value.code == 2 and says in capsys.readouterr().err
    assert {p: p.stat().st_mtime_ns for p in PRETRAINED_DIR.rglob("*")} == before
    # given a folder, the next thing checked is the sweep
    with pytest.raises(SystemExit) as e:
        main(["export-pretrained", "--sweep", str(tmp_path / "none"), "--dest", str(tmp_path)])
    assert e.value.code == 2 and "sweep.json missing" in capsys.readouterr().err


@pytest.mark.parametrize("text", ["{", "[]", '{"sweep": {}}'], ids=["cut", "list", "partial"])
def test_report_on_a_broken_results_json_names_the_file(tmp_path, capsys, text):
    (tmp_path / "results.json").write_text(text)
    with pytest.raises(SystemExit) as e:
        main(["report", str(tmp_path)])
    err = capsys.readouterr().err
    assert e.value.code == 2 and f"{tmp_path / 'results.json'}: " in err, err
    assert len(err.strip().splitlines()) == 1


def test_render_refuses_an_unknown_video_suffix_before_simulating(tmp_path, capsys, monkeypatch):
    import optdrive.sim.env

    def no_env(*a, **kw):
        raise AssertionError("simulated before checking --out")

    monkeypatch.setattr(optdrive.sim.env, "Env", no_env)
    with pytest.raises(SystemExit) as e:
        main(["render", "--out", str(tmp_path / "x.txt")])
    err = capsys.readouterr().err
    assert e.value.code == 2 and "out: " in err and "'.txt'" in err, err


@pytest.mark.parametrize("cmd", ["evaluate", "render"])
def test_which_with_a_shipped_policy_is_refused(cmd, capsys):
    """A shipped policy is one policy: --which 999 was silently ignored."""
    with pytest.raises(SystemExit) as e:
        main([cmd, "--pretrained", "hybrid", "--which", "999"])
    err = capsys.readouterr().err
    assert e.value.code == 2 and "which='999'" in err and "which='best'" in err, err


def test_test_seeds_refuses_negative_workers_first(tmp_path, capsys):
    with pytest.raises(SystemExit) as e:
        main(["test-seeds", str(tmp_path / "none"), "--workers", "-1"])
    assert e.value.code == 2 and "workers=-1" in capsys.readouterr().err


@pytest.mark.slow  # a process of its own (30 s)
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
    monkeypatch.setattr(cli.runtime, "configure", lambda **kw: seen.append(kw["host_devices"]))
    monkeypatch.setattr(cli, "_bench", lambda argv: seen.append("ran"))
    main(["bench", bench])
    assert seen == [os.cpu_count() if many else None, "ran"]


TINY_TRAIN = [
    "--seeds", "2", "--episodes", "2", "--episode-steps", "40", "--warmup-steps", "40",
    "--buffer-size", "400", "--eval-every", "1", "--eval-episodes", "2", "--eval-steps", "20",
    "--n-vehicles", "20", "--density-min", "2", "--density-max", "3", "--batch-size", "16",
    "--no-progress",
]  # fmt: skip


@pytest.mark.slow  # four commands, each compiling its programs (60 s)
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
    # a density the run's 20 vehicles cannot hold: the arrays are sized for it
    main(["evaluate", str(out), "--density", "12", "--which", "best", "--steps", "10", "--json"])
    ev = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert ev["density"] == 12.0 and len(ev["seeds"]) == 1 and ev["mean"]["steps"] == 10
    gif = tmp_path / "policy.gif"
    main(["render", "--run", str(out), "--steps", "15", "--out", str(gif), "--json"])
    metrics = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert gif.stat().st_size > 1000 and metrics["steps"] == 15
    # an episode that was not evaluated: refused, naming those that were
    with pytest.raises(SystemExit) as e:
        main(["evaluate", str(out), "--which", "999"])
    err = capsys.readouterr().err
    assert e.value.code == 2 and "which='999'" in err and "[0, 1, 2, 3]" in err, err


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
        (["--workers", "-1"], "workers=-1"),
    ],
)
def test_reproduce_bad_input_names_the_field_and_writes_nothing(tmp_path, capsys, args, message):
    out = tmp_path / "sweep"
    with pytest.raises(SystemExit) as e:
        main(["reproduce", "--budget", "tiny", "--out", str(out), *args])
    assert e.value.code == 2 and message in capsys.readouterr().err
    assert not out.exists()


@pytest.mark.slow  # a training process of its own
def test_ctrl_c_stops_training_with_one_line_and_the_resume_command(tmp_path, capsys):
    """Ctrl-C mid-run: exit code 130, no traceback, one line naming the command that
    resumes; the checkpoint stays and that command continues from it."""
    out = tmp_path / "run"
    args = [*TINY_TRAIN, "--checkpoint-every", "1"]
    args[args.index("--episodes") + 1] = "1000"  # far more than it gets to
    cmd = [sys.executable, "-m", "optdrive.cli", "train", "--setup", "options",
           "--out", str(out), *args]  # fmt: skip
    proc, output = popen(cmd, env=os.environ | {"PYTHONUNBUFFERED": "1"})
    # training, past its first checkpoint (every episode here, as in the tiny budget)
    wait_until(lambda: (out / "checkpoint.npz").exists(), "the first checkpoint")
    proc.send_signal(signal.SIGINT)
    assert output.finish() == 130, output.text()
    again = f"optdrive train --out {out} --resume"
    assert output.stream("err") == [
        f"optdrive train: interrupted; the last checkpoint is kept; resume with: {again}"
    ], output.text()
    assert output.stream("out") == []
    from optdrive.train.logs import read_csv

    done = max(int(r["episode"]) for r in read_csv(out / "episodes.csv"))
    main(["train", "--out", str(out), "--resume", "--episodes", str(done + 1), "--no-progress"])
    assert json.loads(capsys.readouterr().out.strip().splitlines()[-1])["episodes"] == done + 1


def test_resuming_a_finished_run_returns_its_summary_at_once(tmp_path, monkeypatch, capsys):
    """Nothing compiled, nothing redone (it compiled and evaluated for 35 s), and the
    command says so; more --episodes would train on."""
    import optdrive.train.run as run_mod
    from tests.train.conftest import tiny

    cfg = tiny("options", episodes=2)
    out = tmp_path / "run"
    out.mkdir()
    (out / "config.json").write_text(cfg.to_json())
    (out / "final.npz").write_bytes(b"")
    (out / "summary.json").write_text(json.dumps({"episodes": 2, "setup": "options"}))

    def no_training(*a, **kw):
        raise AssertionError("compiled a finished run")

    monkeypatch.setattr(run_mod, "make_train", no_training)
    main(["train", "--out", str(out), "--resume"])
    captured = capsys.readouterr()
    assert json.loads(captured.out)["episodes"] == 2
    assert "has finished its 2 episodes" in captured.err
    assert run_mod.finished_summary(out, cfg.replace(episodes=3)) is None  # would train on
