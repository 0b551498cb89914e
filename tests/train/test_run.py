"""Runs on disk: kill and resume equals an uninterrupted run; bad input is a clear error
that leaves every file of the run as it was."""

import hashlib
import json
from collections import Counter

import numpy as np
import pytest

from optdrive.agents.config import AgentConfig
from optdrive.sim.config import EnvParams, SimConfig
from optdrive.train import TrainConfig, checkpoint
from optdrive.train.logs import read_csv
from optdrive.train.run import RunWriter, train_run
from optdrive.train.trained import select_best
from tests.train.conftest import tiny
from tests.train.test_logs import tensorboard_scalars

pytestmark = pytest.mark.slow  # trains, kills and resumes runs


def _digest(folder):
    return {
        p.relative_to(folder).as_posix(): hashlib.sha256(p.read_bytes()).hexdigest()
        for p in sorted(folder.rglob("*"))
        if p.is_file()
    }


def _final(out):
    with np.load(out / "final.npz") as z:
        return {k: z[k] for k in z.files if k != "__meta__"}


@pytest.fixture(scope="module")
def uninterrupted(tmp_path_factory):
    out = tmp_path_factory.mktemp("full") / "run"
    train_run(tiny("hybrid"), out, progress=False)
    return out


def test_killed_and_resumed_run_ends_with_the_same_parameters(uninterrupted, tmp_path, monkeypatch):
    out = tmp_path / "run"
    original = RunWriter.save_checkpoint

    def dies_in_checkpoint_3(self, ts):
        if int(ts.episode) == 3:  # episode 3 is logged, its checkpoint never written
            raise KeyboardInterrupt
        original(self, ts)

    monkeypatch.setattr(RunWriter, "save_checkpoint", dies_in_checkpoint_3)
    with pytest.raises(KeyboardInterrupt):
        train_run(tiny("hybrid"), out, progress=False)
    monkeypatch.setattr(RunWriter, "save_checkpoint", original)
    assert (out / "checkpoint.npz").exists() and not (out / "final.npz").exists()
    assert max(r["episode"] for r in read_csv(out / "episodes.csv")) == 3
    # resumed from episode 2: episode 3's rows are redone, not duplicated
    train_run(tiny("hybrid"), out, resume=True, progress=False)
    a, b = _final(uninterrupted), _final(out)
    assert a.keys() == b.keys()
    for k in a:
        np.testing.assert_array_equal(a[k], b[k], err_msg=k)
    for log in ("episodes.csv", "eval.csv"):
        ra, rb = read_csv(uninterrupted / log), read_csv(out / log)
        assert [(r["episode"], r["seed"]) for r in ra] == [(r["episode"], r["seed"]) for r in rb]
        np.testing.assert_allclose([r["return"] for r in ra], [r["return"] for r in rb])
    # TensorBoard shows what the uninterrupted run logged: the resumed process's purge
    # step drops the killed one's episode 3; only the evaluation at the checkpoint, redone
    # on resume, is there twice, with the same values
    tb_a, tb_b = tensorboard_scalars(uninterrupted / "tb"), tensorboard_scalars(out / "tb")
    assert len(list((out / "tb").iterdir())) == 2
    extra = Counter(tb_b) - Counter(tb_a)
    assert not Counter(tb_a) - Counter(tb_b)
    at_checkpoint = {("eval", 2 * tiny().episode_steps)}
    assert extra and {(tag.split("_")[0], step) for tag, step, _ in extra} == at_checkpoint
    summary = json.loads((out / "summary.json").read_text())
    assert summary["episodes"] == 3
    # the resumed process ran episode 3 only (its first, compiling) and two evaluations
    ph = summary["phases_s"]
    assert ph["first_episode"] > 0 and ph["episodes"] == 0.0 and ph["evaluations"] > 0
    assert ph["checkpoints"] > 0 and ph["eval_params"] > 0
    assert sum(ph.values()) == pytest.approx(summary["process_wall_s"])
    assert ph["other"] >= 0
    assert sorted(p.name for p in (out / "params").iterdir()) == [
        f"ep{i:04d}.npz" for i in range(4)
    ]


def test_resume_with_another_config_is_refused_and_changes_nothing(uninterrupted):
    before = _digest(uninterrupted)
    with pytest.raises(ValueError, match=r"seeds \(run: 2, given: 3\)"):
        train_run(tiny("hybrid", seeds=3), uninterrupted, resume=True, progress=False)
    with pytest.raises(ValueError, match=r"agent\.gamma"):
        cfg = tiny("hybrid", agent=AgentConfig(batch_size=16, gamma=0.5))
        train_run(cfg, uninterrupted, resume=True, progress=False)
    with pytest.raises(ValueError, match="a run exists here"):
        train_run(tiny("hybrid"), uninterrupted, progress=False)
    assert _digest(uninterrupted) == before


def test_corrupt_checkpoint_is_refused_and_changes_nothing(uninterrupted, tmp_path):
    import shutil

    out = tmp_path / "run"
    shutil.copytree(uninterrupted, out)
    ck = out / "checkpoint.npz"
    data = bytearray(ck.read_bytes())
    data[len(data) // 2] ^= 0xFF  # one flipped byte inside an array
    ck.write_bytes(bytes(data))
    before = _digest(out)
    with pytest.raises(ValueError, match="corrupt checkpoint"):
        train_run(tiny("hybrid", episodes=4), out, resume=True, progress=False)
    ck.write_bytes(bytes(data[:1000]))  # a truncated file
    before = _digest(out)
    with pytest.raises(ValueError, match="corrupt checkpoint"):
        train_run(tiny("hybrid", episodes=4), out, resume=True, progress=False)
    assert _digest(out) == before


def test_checkpoint_of_another_shape_is_named(tmp_path):
    import jax.numpy as jnp

    checkpoint.save(tmp_path / "c.npz", {"a": jnp.zeros(3)}, {"x": 1})
    tree, meta = checkpoint.load(tmp_path / "c.npz", {"a": jnp.zeros(3)})
    assert meta == {"x": 1} and tree["a"].shape == (3,)
    with pytest.raises(ValueError, match=r"\['a'\] is float32\[3\], expected float32\[4\]"):
        checkpoint.load(tmp_path / "c.npz", {"a": jnp.zeros(4)})


@pytest.mark.parametrize(
    "kw, match",
    [
        ({"setup": "bogus"}, "setup='bogus'"),
        ({"warmup_steps": 32, "agent": AgentConfig(batch_size=64)}, "agent.batch_size=64"),
        ({"seeds": 0}, "seeds=0"),
        ({"env": EnvParams(density_min=5.0, density_max=4.0)}, "env.density_min=5.0"),
        ({"sim": SimConfig(scenario="overtaking")}, "sim.scenario='overtaking'"),
        ({"env": EnvParams(max_steps=7)}, "env.max_steps=7: set by episode_steps"),
        ({"env": EnvParams(rule_slow_lo=-3.0)}, "env.rule_slow_lo=-3.0: traffic='varied' sets it"),
    ],
)
def test_bad_config_is_a_clear_error(kw, match):
    with pytest.raises(ValueError, match=match.replace("[", r"\[").replace(".", r"\.")):
        TrainConfig(**kw)


def test_negative_learning_rate_is_named():
    with pytest.raises(ValueError, match=r"agent\.lr_actor=-0\.001: must be > 0"):
        AgentConfig(lr_actor=-1e-3)


def test_selection_rule_on_synthetic_logs():
    rows = [
        {"seed": s, "episode": e, "reward_mean": v}
        for s, e, v in [
            (0, 10, 0.99),  # best overall, but before 2/3 of training: not a candidate
            (0, 20, 0.80),
            (0, 30, 0.81),
            (1, 20, 0.85),  # the best candidate
            (1, 30, 0.84),
            (2, 30, float("nan")),
        ]
    ]
    assert select_best(rows, 30) == (1, 20, 0.85)
    with pytest.raises(ValueError, match="no evaluation at or after episode 20"):
        select_best(rows[:1], 30)
