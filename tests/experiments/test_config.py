"""Sweep specs: budgets, seed groups, units, validation, serialisation."""

import dataclasses

import pytest

from optdrive.experiments.config import BUDGETS, IDM, Overrides, Sweep, Unit, budget_sweep


def test_budgets():
    paper = budget_sweep("paper")
    t = paper.train
    assert (t.seeds, t.episodes, t.episode_steps, t.buffer_size) == (10, 300, 5000, 1_000_000)
    assert (t.agent.gamma, t.agent.tau, t.agent.lr_critic) == (0.99, 1e-3, 5e-4)
    assert paper.test_episodes == 10 and max(paper.test_densities) > t.env.density_max
    assert min(paper.test_densities) < t.env.density_min
    assert set(BUDGETS) == {"tiny", "quick", "paper"}
    with pytest.raises(ValueError, match="budget='huge'"):
        budget_sweep("huge")


def test_seed_groups_partition_the_seeds():
    sw = dataclasses.replace(budget_sweep("paper"), seed_groups=3)
    groups = [list(sw.group_seeds(g)) for g in range(3)]
    assert sum(groups, []) == list(range(10))
    cfgs = [sw.train_config("options", g) for g in range(3)]
    assert [(c.seeds, c.first_seed, c.setup) for c in cfgs] == [
        (3, 0, "options"), (3, 3, "options"), (4, 6, "options"),
    ]  # fmt: skip


def test_units_and_names():
    sw = dataclasses.replace(budget_sweep("tiny"), setups=("hybrid", "options"), seed_groups=2)
    names = [u.name for u in sw.units()]
    assert names == [
        "train-hybrid-g0", "train-hybrid-g1", "train-options-g0", "train-options-g1",
        "test-hybrid", "test-options", f"test-{IDM}",
    ]  # fmt: skip
    assert Unit("test", "hybrid").name == "test-hybrid"


def test_shipped_policies_are_units_of_their_own_and_follow_the_setups(monkeypatch, tmp_path):
    from optdrive.train import pretrained

    for s in ("hybrid", "options"):
        (tmp_path / s).mkdir()
        (tmp_path / s / "meta.json").write_text("{}")
    monkeypatch.setattr(pretrained, "PRETRAINED_DIR", tmp_path)
    q = budget_sweep("quick")
    assert q.shipped == ("options", "hybrid")  # in the order of the setups
    names = [u.name for u in q.units()]
    assert names[-3:] == [f"test-{IDM}", "test-shipped-options", "test-shipped-hybrid"]
    assert budget_sweep("paper").shipped == () and budget_sweep("tiny").shipped == ()
    assert Overrides(setups=("hybrid", "continuous")).apply(q).shipped == ("hybrid",)
    assert Overrides(shipped=False).apply(q).shipped == ()
    assert Overrides(shipped=True).apply(budget_sweep("tiny")).shipped == ("options", "hybrid")
    d = q.to_dict()
    del d["shipped"]  # a sweep.json written before shipped policies
    assert Sweep.from_dict(d).shipped == ()
    assert Sweep.from_dict(q.to_dict()) == q
    # a shipped setup beyond the paper's (cruise) is shown too, whichever setups train
    (tmp_path / "cruise").mkdir()
    (tmp_path / "cruise" / "meta.json").write_text("{}")
    q = budget_sweep("quick")
    assert q.shipped == ("options", "hybrid", "cruise")
    assert Overrides(setups=("hybrid",)).apply(q).shipped == ("hybrid", "cruise")
    assert Overrides(setups=("cruise",)).apply(q).shipped == ("cruise",)
    assert Overrides(shipped=False).apply(q).shipped == ()


def test_round_trip():
    sw = Overrides(setups=("combined",), seeds=4, seed_groups=2, test_densities=(2.0, 9.0)).apply(
        budget_sweep("quick")
    )
    assert Sweep.from_dict(sw.to_dict()) == sw
    assert (sw.train.seeds, sw.seed_groups, sw.setups) == (4, 2, ("combined",))


def test_the_keep_right_rule_changes_only_that_field_of_the_training_and_test_env():
    q = budget_sweep("quick")
    sw = Overrides(keep_right_rule=0.0).apply(q)
    assert sw.train.env.keep_right_rule == 0.0 and q.train.env.keep_right_rule == 1.0
    assert sw.train.env.replace(keep_right_rule=1.0) == q.train.env
    assert sw.train.env_params().keep_right_rule == 0.0  # what the tests drive under
    assert Sweep.from_dict(sw.to_dict()) == sw


@pytest.mark.parametrize(
    "kw, field",
    [
        ({"setups": ("hybrid", "walk")}, "setups"),
        ({"setups": ()}, "setups"),
        ({"setups": ("hybrid", "hybrid")}, "setups"),
        ({"seed_groups": 3}, "seed_groups"),  # more groups than the 2 seeds
        ({"test_densities": (-1.0,)}, "test_densities"),
        ({"test_steps": 0}, "test_steps"),
        ({"shipped": ("walk",)}, "shipped"),
    ],
)
def test_bad_sweeps_name_the_field(kw, field):
    with pytest.raises(ValueError, match=field):
        dataclasses.replace(budget_sweep("tiny"), **kw)


def test_a_sweep_written_before_a_field_existed_resumes_and_another_is_refused(tmp_path):
    import json

    from optdrive.experiments.sweep import check_sweep_file

    sw = budget_sweep("paper")
    check_sweep_file(tmp_path, sw)
    d = json.loads((tmp_path / "sweep.json").read_text())
    del d["shipped"]  # as written before shipped policies
    (tmp_path / "sweep.json").write_text(json.dumps(d))
    check_sweep_file(tmp_path, sw)  # the same sweep: no error
    other = dataclasses.replace(sw, test_episodes=3)
    with pytest.raises(ValueError, match=r"test_episodes \(sweep: 10, given: 3\)"):
        check_sweep_file(tmp_path, other)
    (tmp_path / "sweep.json").write_text(json.dumps(d | {"walk": 1}))
    with pytest.raises(ValueError, match="unreadable"):
        check_sweep_file(tmp_path, sw)


def test_only_the_quick_budget_compiles_its_tests_for_compile_speed():
    from optdrive.runtime.xla import COMPILE_SPEED

    quick, paper = budget_sweep("quick"), budget_sweep("paper")
    assert quick.test_compiler_options == COMPILE_SPEED
    assert paper.test_compiler_options is None and not budget_sweep("tiny").fast_test_compile
    assert Sweep.from_dict(quick.to_dict()) == quick
    d = quick.to_dict()
    del d["fast_test_compile"]  # a sweep.json written before the option
    assert Sweep.from_dict(d).test_compiler_options is None
