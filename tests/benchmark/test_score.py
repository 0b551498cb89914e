"""The benchmark's figures: intervals, the safety layer's change, jerk, the per-task and
overall figures on hand-made traces; agents and the CLI's errors."""

import json
import math
import sys
from types import SimpleNamespace

import gymnasium
import numpy as np
import pytest
from scipy import stats

from optdrive.benchmark import agents
from optdrive.benchmark import scoring as score
from optdrive.benchmark.suite import get_suite
from optdrive.cli import main
from optdrive.experiments.claims import overtaking_jerk
from optdrive.gym import action_space
from optdrive.rollout import metrics
from optdrive.sim.safety import sigma_pwl
from tests.rollout.test_metrics import traj


def test_mean_interval_is_students_t_over_episodes():
    x = np.array([0.90, 0.95, 0.97, 0.93, 0.99])
    m, lo, hi, sd = score.mean_interval(x)
    se = x.std(ddof=1) / math.sqrt(x.size)
    want = stats.t.interval(0.95, x.size - 1, loc=x.mean(), scale=se)
    assert m == pytest.approx(x.mean()) and (lo, hi) == pytest.approx(want)
    assert sd == pytest.approx(x.std(ddof=1))
    assert math.isnan(score.mean_interval([0.5])[1])  # one episode: no interval


def test_strata_interval_combines_standard_errors():
    m, lo, hi = score.strata_interval([0.9, 0.8], [0.1, 0.0], [10, 10])
    assert m == pytest.approx(0.85)
    se = math.sqrt(0.1**2 / 10) / 2  # the second stratum adds no variance: df = 9
    assert hi - m == pytest.approx(stats.t.ppf(0.975, 9) * se)
    assert m - lo == pytest.approx(hi - m)
    assert score.strata_interval([0.9, 0.8], [0.0, 0.0], [5, 5])[1:] == pytest.approx((0.85, 0.85))


def test_reference_change_is_the_references_difference_under_the_two_bounds():
    safe = np.array([-3.0, 2.0, -1.0, 1.5])
    phys = np.array([-25.0, 10.0, -4.0, 4.0])
    x = np.array([[0.5, -1.0], [0.0, 0.0]])
    ch = score.reference_change(x, np.stack([safe, safe]), np.stack([phys, phys]), 1e-2)
    want_v = abs(float(sigma_pwl(0.5, -3.0, 2.0)) - float(sigma_pwl(0.5, -25.0, 10.0)))
    assert ch[0, 0] == pytest.approx(want_v) and ch[0, 1] == pytest.approx(3.0, abs=1e-5)
    assert np.all(ch[1] == 0.0)  # x = 0 keeps speed and offset under any bounds
    same = score.reference_change(x[:, :1], np.stack([phys, phys]), np.stack([phys, phys]), 1e-2)
    assert same.shape == (2, 1) and np.all(same == 0.0)


def test_jerk_rms_is_the_papers_speed_jerk_per_episode():
    rng = np.random.default_rng(0)
    v = 25.0 + np.cumsum(rng.normal(0, 0.1, 50))
    tr = traj(np.full(50, 1.8), v=v)
    rms, *_ = overtaking_jerk({"v": v, "t": np.arange(50) * 0.1, "d": np.full(50, 1.8)})
    assert float(metrics.jerk_rms(tr, 0.1)) == pytest.approx(rms, rel=1e-4)
    # steps after the episode's end and across an episode's start do not count
    alive = np.arange(50) < 30
    cut = traj(np.full(50, 1.8), v=np.where(alive, v, 0.0), alive=alive)
    assert float(metrics.jerk_rms(cut, 0.1)) == pytest.approx(
        overtaking_jerk({"v": v[:30], "t": np.arange(30) * 0.1, "d": np.zeros(30)})[0], rel=1e-4
    )
    first = np.zeros(50, bool)
    first[[0, 25]] = True
    jumped = traj(np.full(50, 1.8), v=np.where(np.arange(50) < 25, v, v + 10.0), first=first)
    assert float(metrics.jerk_rms(jumped, 0.1)) < 10.0 / 0.01  # the jump is not a jerk


def test_task_and_overall_figures_of_hand_made_traces():
    task = get_suite("smoke")[0]
    e, t = 4, 60
    d = np.full((e, t), 1.8)
    reward = np.full((e, t), 0.9) + 0.01 * np.arange(e)[:, None]
    alive = np.ones((e, t), bool)
    alive[3, 40:] = False  # episode 3 ends in a collision at step 39
    coll = np.zeros((e, t), bool)
    coll[3, 39] = True
    over = np.zeros((e, t), bool)
    over[0, :6] = True
    tr = traj(d, reward=np.where(alive, reward, 0.0), alive=alive, collision=coll,
              overridden=over)  # fmt: skip
    probe = {
        "x": np.full((e, t, 1), 0.5),
        "safe": np.broadcast_to([-3.0, 2.0, -1.0, 1.0], (e, t, 4)),
        "phys": np.broadcast_to([-3.0, 2.0, -1.0, 1.0], (e, t, 4)).copy(),
    }
    probe["phys"][1, :10, 1] = 10.0  # a wider physical upper bound: 10 changed steps
    f = score.task_figures(task, tr, probe, None, True)
    steps = 3 * t + 40
    assert f["steps"] == steps and f["collisions"] == 1 and f["episodes"] == e
    assert f["collisions_per_1000_steps"] == pytest.approx(1000 / steps)
    assert f["reward_mean"] == pytest.approx(np.mean([0.9, 0.91, 0.92, 0.93]))
    assert f["override_rate"] == pytest.approx(6 / steps)
    assert f["change_rate"] == pytest.approx(10 / steps)
    assert f["intervention_rate"] == pytest.approx(16 / steps)
    dv = float(sigma_pwl(0.5, -3.0, 10.0)) - float(sigma_pwl(0.5, -3.0, 2.0))
    assert f["dv_change_mean"] == pytest.approx(10 * dv / steps, rel=1e-5)
    assert f["dd_change_mean"] is None and f["lane_changes"] == 0
    assert f["right_lane_share"] == 1.0 and f["speed_mean"] == pytest.approx(20.0)
    off = score.task_figures(task, tr, None, None, False)
    assert off["intervention_rate"] is None and off["collisions"] == 1
    g = dict(f, steps=2 * steps, reward_mean=0.5, reward_sd=0.0, collisions=0, override_rate=0.0)
    o = score.overall_figures([f, g])
    assert o["reward_mean"] == pytest.approx((f["reward_mean"] + 0.5) / 2)
    assert o["collisions"] == 1 and o["steps"] == 3 * steps
    assert o["override_rate"] == pytest.approx(6 / (3 * steps))


class StubModel:
    """What sb3_agent reads of an SB3 model."""

    def __init__(self, space, obs=59):
        self.action_space = space
        self.observation_space = SimpleNamespace(shape=(obs,))
        self.calls = []

    def predict(self, obs, deterministic=False, **kw):
        self.calls.append((deterministic, kw))
        n = obs.shape[0]
        if hasattr(self.action_space, "n"):
            return np.full(n, 1, np.int64), None
        return np.zeros((n, 2), np.float32), None


def test_an_sb3_model_drives_the_mode_of_its_action_space():
    m = StubModel(action_space("options"))
    a = agents.sb3_agent(m, masked=True)
    assert a.mode.name == "options" and a.obs_size == 59 and a.kind == "sb3"
    mask = np.ones((3, 6), bool)
    out = a.act(np.zeros((3, 59), np.float32), mask)
    assert out.shape == (3,) and out.dtype == np.int64
    assert m.calls[-1][0] and m.calls[-1][1]["action_masks"] is mask
    assert agents.sb3_agent(StubModel(action_space("continuous"))).mode.name == "continuous"
    with pytest.raises(ValueError, match="mode='hybrid': the model's action space"):
        agents.sb3_agent(StubModel(action_space("options")), "hybrid")
    with pytest.raises(ValueError, match="no mode's"):
        agents.sb3_agent(StubModel(gymnasium.spaces.Discrete(5)))


def test_sb3_missing_is_a_clear_error(monkeypatch):
    monkeypatch.setitem(sys.modules, "stable_baselines3", None)
    with pytest.raises(ValueError, match="needs stable-baselines3, which is not installed"):
        agents.from_sb3("model.zip", "PPO")
    with pytest.raises(ValueError, match="algo='XYZ'"):
        agents.from_sb3("model.zip", "XYZ")


def test_agents_are_checked_before_any_work():
    with pytest.raises(ValueError, match="mode='options': agent hybrid drives mode 'hybrid'"):
        score.score("hybrid", "smoke", mode="options")
    with pytest.raises(ValueError, match="mode: required for a callable"):
        score.score(lambda obs: obs, "smoke")
    with pytest.raises(ValueError, match="agent='nobody'"):
        score.score("nobody", "smoke")
    narrow = agents.from_callable(lambda obs: obs, "continuous", "narrow", obs_size=12)
    with pytest.raises(ValueError, match="agent narrow: observes 12 values"):
        score.score(narrow, "smoke")


@pytest.mark.parametrize(
    "args, message",
    [
        (["--suite", "nope", "--fixed", "idm"], "suite='nope'"),
        (["--suite", "smoke", "--tasks", "nope", "--fixed", "idm"], "task='nope'"),
        (["--suite", "smoke"], "give exactly one of"),
        (["--suite", "smoke", "--pretrained", "hybrid", "--mode", "options"], "drives mode"),
        (["--suite", "smoke", "--callable", "math:sqrt"], "--mode: required"),
        (["--suite", "smoke", "--callable", "nomodule:x", "--mode", "options"], "cannot import"),
        (["--suite", "smoke", "--sb3", "m.zip"], "--algo: required"),
        (["--suite", "smoke", "--pretrained", "nope"], "pretrained='nope'"),
    ],
)
def test_score_bad_input_is_one_line_naming_it(args, message, capsys):
    with pytest.raises(SystemExit) as e:
        main(["score", *args])
    err = capsys.readouterr().err.strip()
    assert e.value.code == 2 and err.startswith("optdrive score: error: ")
    assert message in err and "\n" not in err


def test_a_jax_policy_is_an_agent_of_the_compiled_path():
    from optdrive.rollout import ZeroPolicy

    a = agents.from_policy(ZeroPolicy(), None, "zero", obs_size=66)
    assert a.compiled and a.mode.name == "continuous" and a.kind == "policy"
    assert a.describe() == {"name": "zero", "kind": "policy", "mode": "continuous"}
    assert agents.resolve(a, "continuous") is a
    with pytest.raises(ValueError, match="policy=.*: needs a mode and act"):
        agents.from_policy(lambda obs: obs)


def _fields(d, at=""):
    """The key paths of a nested dict (what a score's JSON holds, not its values)."""
    out = set()
    for k, v in d.items():
        out.add(f"{at}.{k}")
        if isinstance(v, dict):
            out |= _fields(v, f"{at}.{k}")
    return out


@pytest.fixture(scope="module")
def ppo_zip(tmp_path_factory):
    """A PPO model saved by a tiny run through the SB3 adapter (continuous mode)."""
    pytest.importorskip("stable_baselines3")
    from stable_baselines3 import PPO

    from optdrive.sb3 import make_vec_env
    from optdrive.sim import EnvParams

    venv = make_vec_env(2, mode="continuous", params=EnvParams(max_steps=20))
    model = PPO("MlpPolicy", venv, n_steps=16, batch_size=32, n_epochs=1, seed=0, device="cpu")
    model.learn(32)
    path = tmp_path_factory.mktemp("sb3") / "model.zip"
    model.save(path)
    venv.close()
    return path


@pytest.mark.slow  # trains a tiny PPO, scores it (vector env) and a shipped policy (compiled)
def test_score_of_a_real_sb3_model_has_the_fields_of_a_shipped_policys(ppo_zip, capsys):
    main(["score", "--sb3", str(ppo_zip), "--algo", "PPO", "--suite", "smoke", "--json"])
    sb3 = json.loads(capsys.readouterr().out)
    main(["score", "--pretrained", "hybrid", "--suite", "smoke", "--json"])
    shipped = json.loads(capsys.readouterr().out)
    assert _fields(sb3) == _fields(shipped)
    assert sb3["agent"] == {"name": "PPO model.zip", "kind": "sb3", "mode": "continuous"}
    assert list(sb3["tasks"]) == [t.name for t in get_suite("smoke")]
    for k in ("suite", "suite_version", "fingerprint", "safety_layer"):
        assert sb3[k] == shipped[k], k
    assert sb3["overall"]["collisions"] == 0 and sb3["overall"]["steps"] > 0
    # the continuous part was measured against the physical bounds: a change rate
    assert 0.0 <= sb3["overall"]["change_rate"] <= 1.0


@pytest.mark.slow  # trains a tiny PPO (the fixture) and a CartPole model
def test_an_sb3_model_of_another_action_space_is_one_line_naming_it(ppo_zip, tmp_path, capsys):
    from stable_baselines3 import PPO

    cases = [
        (["--sb3", str(ppo_zip), "--mode", "options"], "mode='options': the model's action space"),
        (["--sb3", str(tmp_path / "none.zip")], "no such model file"),
    ]
    cartpole = tmp_path / "cartpole.zip"
    PPO("MlpPolicy", "CartPole-v1", device="cpu").save(cartpole)
    cases.append((["--sb3", str(cartpole)], "action space Discrete(2) is no mode's"))
    for args, message in cases:
        with pytest.raises(SystemExit) as e:
            main(["score", *args, "--algo", "PPO", "--suite", "smoke"])
        err = capsys.readouterr().err.strip()
        assert e.value.code == 2 and err.startswith("optdrive score: error: "), err
        assert message in err and "\n" not in err, err
