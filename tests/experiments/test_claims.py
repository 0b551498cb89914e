"""Each claim check on synthetic report data: holds, does not hold, or not measured."""

import copy

import numpy as np
import pytest

from optdrive.experiments import claims as C


def lanes(count, mean, std, overshoot):
    return {
        "count": count,
        "time": {"mean": mean, "std": std},
        "overshoot": {"max": overshoot},
    }


def data(steps=3e5):
    k = np.linspace(0, steps, 31)
    rise = {"continuous": 5e4, "hybrid": 5e4, "options": 2e5, "combined": 1e5}
    training, tests = {}, {}
    for s, tau in rise.items():
        curve = 0.9 - 0.3 * np.exp(-k / tau)
        training[s] = {
            "env_steps": k.tolist(),
            "reward_mean": [curve.tolist(), (curve - 0.01).tolist()],
            "final_scores": [0.8, 0.8 - (0.01 if s == "hybrid" else 0.05)],
            "train_collisions": 0,
            "eval_collisions": 0,
        }
        tests[s] = {
            "test_collisions": 0,
            "density": {"densities": [1, 5], "reward_mean": {"mean": [0.9, 0.85]}},
            "lane_changes": lanes(10, 5.0, 0.1, 0.0)
            if s != "continuous"
            else lanes(10, 3.0, 1.5, 0.4),
            "speed_change_share": 0.05 if s == "combined" else float("nan"),
        }
    training["hybrid"]["final_scores"] = [0.85, 0.84]
    tests["idm"] = {
        "test_collisions": 0,
        "density": {"densities": [1, 5], "reward_mean": {"mean": [0.8, 0.7]}},
    }
    return {"training": training, "tests": tests}


def verdicts(d):
    return [row["verdict"] for row in C.claims(d)]


def test_all_claims_hold_on_data_made_to_fit_them():
    assert verdicts(data()) == [C.HOLDS] * 6
    assert len(C.claims(data())) == 6


@pytest.mark.parametrize(
    "edit, index",
    [
        (lambda d: d["training"]["options"].update(train_collisions=1), 0),
        (lambda d: d["tests"]["hybrid"].update(test_collisions=2), 0),
        (lambda d: d["training"]["combined"].update(final_scores=[0.9, 0.89]), 1),  # best mean
        (lambda d: d["training"]["hybrid"].update(final_scores=[0.9, 0.6]), 1),  # wide spread
        (lambda d: d["tests"]["idm"]["density"]["reward_mean"].update(mean=[0.8, 0.86]), 3),
        (lambda d: d["tests"]["hybrid"].update(lane_changes=lanes(3, 7.0, 0.1, 0.0)), 4),
        (lambda d: d["tests"]["options"].update(lane_changes=lanes(3, 5.0, 0.1, 0.5)), 4),
        (lambda d: d["tests"]["continuous"].update(lane_changes=lanes(3, 5.0, 0.05, 0.0)), 4),
        (lambda d: d["tests"]["combined"].update(speed_change_share=0.001), 5),
    ],
)
def test_each_claim_fails_when_its_measurement_says_so(edit, index):
    d = copy.deepcopy(data())
    edit(d)
    v = verdicts(d)
    assert v[index] == C.FAILS
    assert v[:index] + v[index + 1 :] == [C.HOLDS] * 5


def test_convergence_needs_a_long_enough_budget_and_slow_options():
    assert verdicts(data(steps=1e5))[2] == C.NOT_MEASURED
    d = data()
    d["training"]["options"]["reward_mean"] = d["training"]["hybrid"]["reward_mean"]
    assert verdicts(d)[2] == C.FAILS  # options as fast as hybrid


def test_not_measured_without_the_setups_or_events():
    d = data()
    del d["training"]["combined"]
    assert verdicts(d)[5] == C.NOT_MEASURED
    d = data()
    d["tests"]["hybrid"]["lane_changes"] = lanes(0, float("nan"), float("nan"), float("nan"))
    assert verdicts(d)[4] == C.NOT_MEASURED
    d = data()
    d["tests"]["combined"]["speed_change_share"] = None
    assert verdicts(d)[5] == C.NOT_MEASURED


def test_convergence_step_of_a_step_curve():
    steps = np.arange(10) * 1e4
    curve = np.where(steps >= 4e4, 1.0, 0.0)
    # the EMA of a step: first within 10 % of the rise of its late level
    y = C.convergence_step(steps, [curve], alpha=1.0)
    assert y == 4e4


def test_convergence_step_does_not_depend_on_the_evaluation_interval():
    """A curve rising to its plateau by 2e5 steps converges at about 2e5 steps whether it
    is evaluated every 5e4 or every 1e4 steps (an EMA over evaluations would date it by
    the interval instead)."""
    for every in (1e4, 5e4):
        steps = np.arange(0, 4e5 + 1, every)
        curve = np.minimum(steps / 2e5, 1.0) + 0.01 * np.sin(steps)
        assert 1.5e5 <= C.convergence_step(steps, [curve, curve]) <= 2e5
