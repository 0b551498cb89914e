"""The paper's selection rule over a sweep's seed groups, on synthetic evaluation logs."""

import pytest

from optdrive.experiments.config import budget_sweep
from optdrive.experiments.units import run_dir, select
from optdrive.train.logs import EVAL_FIELDS, CsvLog


def write_evals(out, sweep, setup, table):
    """table[(global seed, episode)] = reward_mean; rows go to each seed's group."""
    for g in range(sweep.seed_groups):
        seeds = sweep.group_seeds(g)
        d = run_dir(out, setup, g)
        d.mkdir(parents=True)
        log = CsvLog(d / "eval.csv", EVAL_FIELDS)
        rows = []
        for (seed, ep), r in sorted(table.items(), key=lambda x: x[0][1]):
            if seed in seeds:
                rows.append(
                    {k: 0 for k in EVAL_FIELDS}
                    | {"seed": seed - seeds.start, "episode": ep, "reward_mean": r}
                )
        log.write(rows)
        log.close()


@pytest.fixture
def sweep():
    sw = budget_sweep("tiny")
    import dataclasses

    return dataclasses.replace(sw, train=sw.train.replace(seeds=4, episodes=9), seed_groups=2)


def test_best_late_evaluation_over_all_groups(tmp_path, sweep):
    table = {(s, ep): 0.5 for s in range(4) for ep in (0, 3, 6, 9)}
    table[(1, 3)] = 0.99  # before 2/3 of training (episode 6): not eligible
    table[(3, 6)] = 0.8  # seed 3 is in group 1 (seeds 2, 3), local index 1
    table[(0, 9)] = 0.7
    write_evals(tmp_path, sweep, "hybrid", table)
    sel = select(tmp_path, sweep, "hybrid")
    assert sel == {"seed": 3, "group": 1, "episode": 6, "reward_mean": 0.8}


def test_ties_go_to_the_lower_seed_then_the_earlier_episode(tmp_path, sweep):
    table = {(s, ep): 0.6 for s in range(4) for ep in (6, 9)}
    write_evals(tmp_path, sweep, "options", table)
    assert select(tmp_path, sweep, "options")["seed"] == 0
    assert select(tmp_path, sweep, "options")["episode"] == 6


def test_no_late_evaluation_is_an_error(tmp_path, sweep):
    write_evals(tmp_path, sweep, "options", {(s, 0): 0.5 for s in range(4)})
    with pytest.raises(ValueError, match="no evaluation at or after episode 6"):
        select(tmp_path, sweep, "options")
