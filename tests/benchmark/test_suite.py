"""The task suites: the paper's tests as named tasks, their Gymnasium ids, and the shipped
scorecards' agreement with the suites' definitions."""

import dataclasses

import gymnasium
import numpy as np
import pytest

from optdrive.benchmark import reference, suite
from optdrive.runtime.registration import TASK_IDS, register_gym_envs
from optdrive.sim.config import TRAFFIC_MIXES


def names(s):
    return [t.name for t in suite.get_suite(s)]


def test_the_full_suite_holds_the_papers_tests_and_the_mixes():
    tasks = {t.name: t for t in suite.get_suite("full")}
    assert tasks["overtaking"].config.scenario == "overtaking"
    assert tasks["cut_in"].config.scenario == "cut_in"
    assert tasks["hwsim"].config.road == "hwsim"
    dens = [t for t in tasks.values() if t.name.startswith("density_")]
    got = sorted(float(t.params.density_min) for t in dens)
    assert got == sorted([*suite.PAPER_DENSITIES, suite.BEYOND_DENSITY])
    assert max(got) > max(suite.PAPER_DENSITIES)
    for t in dens:  # fixed densities, the paper's test length, the same keys at each
        assert t.params.density_min == t.params.density_max and t.steps == 5000
    assert len({t.seed for t in dens}) == 1 and len({t.config for t in dens}) == 1
    for m in ("mixed", "idm", "rule", "fast", "spread", "lorry"):
        t = tasks[f"traffic_{m}"]
        for k, v in TRAFFIC_MIXES[m].items():
            assert getattr(t.params, k) == v, (m, k)


@pytest.mark.parametrize("name", sorted(suite.SUITES))
def test_every_task_is_fixed_and_valid(name):
    tasks = suite.get_suite(name)
    assert len(set(names(name))) == len(tasks)
    for t in tasks:
        assert t.params.max_steps == t.steps and t.episodes >= 1
        assert t.params.safety_layer == 1.0
    smoke = suite.get_suite("smoke")
    assert all(t.episodes == 2 for t in smoke) and len(smoke) < len(suite.get_suite("full"))


def test_a_task_changed_changes_the_fingerprint():
    tasks = suite.get_suite("full")
    fp = suite.fingerprint(tasks)
    assert suite.fingerprint(tasks) == fp
    moved = dataclasses.replace(tasks[0], seed=tasks[0].seed + 1)
    assert suite.fingerprint((moved, *tasks[1:])) != fp
    longer = tasks[1].params.replace(w_r=0.5)
    assert suite.fingerprint((tasks[0], dataclasses.replace(tasks[1], params=longer))) != fp


def test_bad_tasks_and_names_are_errors():
    with pytest.raises(ValueError, match="suite='nope': must be one of"):
        suite.get_suite("nope")
    with pytest.raises(ValueError, match="task='nope': not in this suite"):
        suite.select(suite.get_suite("smoke"), ["nope"])
    t = suite.get_suite("smoke")[0]
    with pytest.raises(ValueError, match="max_steps must equal steps"):
        dataclasses.replace(t, steps=t.steps + 1)


def test_groups_share_one_program_per_config_and_length():
    full = suite.get_suite("full")
    groups = suite.groups(full)
    assert sum(len(g) for g in groups) == len(full)
    for g in groups:
        assert len({(t.config, t.episodes, t.steps) for t in g}) == 1
    assert len(groups) == len({(t.config, t.episodes, t.steps) for t in full})


def test_every_full_task_has_a_gymnasium_id():
    register_gym_envs()
    assert set(TASK_IDS) == {t.gym_id for t in suite.get_suite("full")}
    for env_id, task in TASK_IDS.items():
        spec = gymnasium.spec(env_id)
        assert spec.kwargs == {"task": task} and suite.gym_task(task).gym_id == env_id


def test_gymnasium_make_builds_the_tasks_env():
    env = gymnasium.make("optdrive/Overtaking-v0", mode="hybrid")
    t = suite.gym_task("overtaking")
    inner = env.unwrapped
    assert inner.config == t.config and inner.params.max_steps == t.steps
    assert inner.mode.name == "hybrid"
    obs, info = env.reset(seed=0)
    assert obs.shape == env.observation_space.shape
    assert info["lane"] == 0 and info["right_open"] and info["gap"] < 80.0
    obs, r, term, trunc, info = env.step((np.zeros(1, np.float32), 1))
    assert np.isfinite(r) and not term and info["t"] == 1
    with pytest.raises(ValueError, match="fixes"):
        gymnasium.make("optdrive/CutIn-v0", scenario="random")
    how = {"num_envs": 2, "vectorization_mode": "vector_entry_point"}
    venv = gymnasium.make_vec("optdrive/CutIn-v0", **how)
    assert venv.unwrapped.config == suite.gym_task("cut_in").config


@pytest.mark.parametrize("name", sorted(suite.SUITES))
def test_the_shipped_scorecard_is_of_this_suite(name):
    """A task changed without rewriting its scorecard (optdrive score --write-reference)
    fails here."""
    ref = reference.load_reference(name)
    assert ref is not None, f"no shipped scorecard for suite {name}"
    tasks = suite.get_suite(name)
    assert ref["suite_version"] == suite.SUITE_VERSION
    assert ref["fingerprint"] == suite.fingerprint(tasks)
    assert ref["task_fingerprints"] == reference.task_fingerprints(tasks)
    assert set(ref["drivers"]) == set(reference.REFERENCE_DRIVERS)
    for d, r in ref["drivers"].items():
        assert list(r["tasks"]) == names(name), d
        assert r["agent"]["mode"] == ("continuous" if d == "idm" else d)
    rows = reference.reference_rows(name, names(name))
    assert rows["stale"] == [] and set(rows["drivers"]) == set(reference.REFERENCE_DRIVERS)
