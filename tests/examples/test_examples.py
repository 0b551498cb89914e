"""The examples in examples/ run end to end at a tiny budget: each trains, saves its
model, scores it on the smoke suite and writes the score (every task, the suite's
version, no ego collision with the safety layer)."""

import json
import subprocess
import sys
from pathlib import Path

import pytest

from optdrive.benchmark.suite import SUITE_VERSION, get_suite

ROOT = Path(__file__).resolve().parents[2]
SMOKE = [t.name for t in get_suite("smoke")]


def _run(script: str, out: Path, *flags: str) -> dict:
    cmd = [sys.executable, str(ROOT / "examples" / script), "--out", str(out), "--json", *flags]
    done = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, timeout=1200)
    assert done.returncode == 0, f"{script}:\n{done.stdout[-2000:]}\n{done.stderr[-3000:]}"
    assert "reference drivers" in done.stdout  # the printed table, with the reference rows
    return json.loads((out / "score.json").read_text())


def _check_score(score: dict, mode: str) -> None:
    assert score["suite"] == "smoke" and score["suite_version"] == SUITE_VERSION
    assert list(score["tasks"]) == SMOKE
    assert score["agent"]["mode"] == mode and score["safety_layer"] is True
    assert score["overall"]["collisions"] == 0, score["overall"]
    for name, task in score["tasks"].items():
        assert task["collisions"] == 0 and task["steps"] > 0, (name, task)


@pytest.mark.slow  # trains PPO in torch, then scores it through the vector env (3 min)
def test_sb3_ppo_example(tmp_path):
    pytest.importorskip("stable_baselines3")
    score = _run("sb3_ppo.py", tmp_path, "--timesteps", "256", "--envs", "4")
    assert (tmp_path / "model.zip").is_file()
    assert score["agent"]["kind"] == "sb3"
    _check_score(score, "continuous")


@pytest.mark.slow  # compiles the PPO update and the benchmark's rollouts (3 min)
def test_ppo_jax_example(tmp_path):
    score = _run("ppo_jax.py", tmp_path, "--timesteps", "1024", "--envs", "8", "--steps", "32")
    assert (tmp_path / "params.msgpack").stat().st_size > 0
    assert score["agent"] == {"name": "ppo_jax", "kind": "policy", "mode": "continuous"}
    _check_score(score, "continuous")
