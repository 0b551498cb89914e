"""Each claim check on synthetic report data: holds, does not hold, or not measured."""

import copy

import numpy as np
import pytest

from optdrive.experiments import claims as C
from tests.paper_source import paper_tex

DENS = [1.0, 5.0, 12.0, 20.0]  # 1 below the training range (3 to 8), the last two above it


def lanes(count, mean, std, overshoot):
    return {
        "count": count,
        "time": {"mean": mean, "std": std},
        "overshoot": {"max": overshoot},
    }


def overtaking(kind):
    """Speed traces (0.1 s steps): a smooth cosine ramp, or 2 m/s steps taken at 2 m/s^2."""
    t = np.arange(1, 301) * 0.1
    if kind == "smooth":
        v = 25.0 + 2.5 * (1 - np.cos(np.pi * np.clip((t - 5) / 20, 0, 1)))
    else:  # bang-bang velocity changes: the acceleration jumps 0 <-> 2 m/s^2
        a = np.where((t % 4.0) < 1.0, 2.0, 0.0)
        v = 25.0 + np.cumsum(a) * 0.1
    return {"t": t.tolist(), "v": v.tolist(), "d": np.zeros_like(t).tolist()}


def data(steps=5e5):
    k = np.linspace(0, steps, 51)
    rise = {"continuous": 5e4, "hybrid": 5e4, "options": 2e5, "combined": 1e5}
    wall = {"continuous": 100.0, "options": 110.0, "combined": 120.0, "hybrid": 130.0}
    high = {"continuous": 0.8, "hybrid": 0.81, "options": 0.7, "combined": 0.72}
    training, tests = {}, {}
    for s, tau in rise.items():
        curve = 0.9 - 0.3 * np.exp(-k / tau)
        training[s] = {
            "env_steps": k.tolist(),
            "reward_mean": [curve.tolist(), (curve - 0.01).tolist()],
            "final_scores": [0.8, 0.8 - (0.01 if s == "hybrid" else 0.05)],
            "train_collisions": 0,
            "eval_collisions": 0,
            "train_wall_s": wall[s],
        }
        falls = s in ("continuous", "hybrid")
        tests[s] = {
            "test_collisions": 0,
            "density": {
                "densities": DENS,
                "reward_mean": {"mean": [0.9, 0.85, high[s], high[s] - 0.05]},
                "centre_offset": {"mean": [0.3] * 4 if s == "continuous" else [0.02] * 4},
                "right_lane_share": {"mean": [0.9, 0.7, 0.5, 0.4] if falls else [0.9] * 4},
            },
            "lane_changes": lanes(10, 5.0, 0.1, 0.0)
            if s != "continuous"
            else lanes(10, 3.0, 1.5, 0.4),
            "speed_change_share": 0.5 if s == "combined" else float("nan"),
            "overtaking": overtaking("steps" if s in ("options", "combined") else "smooth"),
        }
    tests["continuous"]["overtaking"]["v"] = (
        np.asarray(tests["continuous"]["overtaking"]["v"]) + 0.02 * np.sin(np.arange(300))
    ).tolist()
    training["hybrid"]["final_scores"] = [0.85, 0.84]
    tests["idm"] = {
        "test_collisions": 0,
        "density": {"densities": DENS, "reward_mean": {"mean": [0.8, 0.7, 0.6, 0.5]}},
    }
    return {
        "training": training,
        "tests": tests,
        "train_density_min": 3.0,
        "train_density_max": 8.0,
    }


NAMES = [f.__name__ for f in C.CHECKS]


def verdicts(d) -> dict:
    return dict(zip(NAMES, (row["verdict"] for row in C.claims(d)), strict=True))


def test_all_claims_hold_on_data_made_to_fit_them_and_say_how_they_are_judged():
    assert verdicts(data()) == {n: C.HOLDS for n in NAMES}
    assert all(row["test"] for row in C.claims(data()))


@pytest.mark.parametrize(
    "edit, name",
    [
        (lambda d: d["training"]["options"].update(train_collisions=1), "no_crashes"),
        (lambda d: d["tests"]["hybrid"].update(test_collisions=2), "no_crashes"),
        (lambda d: d["training"]["combined"].update(final_scores=[0.9, 0.89]), "hybrid_best"),
        (lambda d: d["training"]["hybrid"].update(final_scores=[0.9, 0.6]), "hybrid_best"),
        (
            lambda d: d["tests"]["idm"]["density"]["reward_mean"].update(mean=[0.8, 0.86, 0, 0]),
            "beats_idm",
        ),
        (
            lambda d: d["tests"]["options"]["density"]["reward_mean"].update(
                mean=[0.9, 0.85, 0.9, 0.9]
            ),
            "high_density_best",
        ),
        (
            lambda d: d["tests"]["hybrid"].update(lane_changes=lanes(3, 7.0, 0.1, 0.0)),
            "lane_changes",
        ),
        (
            lambda d: d["tests"]["options"].update(lane_changes=lanes(3, 5.0, 0.1, 0.5)),
            "lane_changes",
        ),
        (
            lambda d: d["tests"]["continuous"].update(lane_changes=lanes(3, 5.0, 0.05, 0.0)),
            "lane_changes",
        ),
        (
            lambda d: d["tests"]["combined"].update(speed_change_share=0.001),
            "combined_speed_change",
        ),
        (  # '~50 %': below the band's lower end, 5/12
            lambda d: d["tests"]["combined"].update(speed_change_share=0.40),
            "combined_speed_change",
        ),
        (  # and above its upper end, 7/12
            lambda d: d["tests"]["combined"].update(speed_change_share=0.60),
            "combined_speed_change",
        ),
        (lambda d: d["training"]["hybrid"].update(train_wall_s=300.0), "wall_clock"),
        (
            lambda d: d["tests"]["hybrid"]["density"]["centre_offset"].update(mean=[0.4] * 4),
            "option_setups_centred",
        ),
        (  # options' right-lane share falls faster: below hybrid's above the range
            lambda d: d["tests"]["options"]["density"]["right_lane_share"].update(
                mean=[0.9, 0.6, 0.3, 0.2]
            ),
            "right_lane_less",
        ),
        (  # hybrid above combined where it counts, below it inside the training range
            lambda d: d["tests"]["hybrid"]["density"]["right_lane_share"].update(
                mean=[0.9, 0.2, 0.95, 0.95]
            ),
            "right_lane_less",
        ),
        (
            lambda d: d["tests"]["hybrid"].update(overtaking=overtaking("steps")),
            "velocity_profiles",
        ),
        (
            lambda d: d["tests"]["options"].update(overtaking=overtaking("smooth")),
            "velocity_profiles",
        ),
    ],
)
def test_each_claim_fails_when_its_measurement_says_so(edit, name):
    d = copy.deepcopy(data())
    edit(d)
    v = verdicts(d)
    assert v[name] == C.FAILS
    assert {k: x for k, x in v.items() if k != name} == {n: C.HOLDS for n in NAMES if n != name}


def test_convergence_needs_a_long_enough_budget_and_slow_options():
    assert verdicts(data(steps=3e5))["convergence"] == C.NOT_MEASURED
    d = data()
    d["training"]["options"]["reward_mean"] = d["training"]["hybrid"]["reward_mean"]
    assert verdicts(d)["convergence"] == C.FAILS  # options as fast as hybrid


def test_not_measured_without_the_setups_or_events():
    d = data()
    del d["training"]["combined"]
    v = verdicts(d)
    assert v["combined_speed_change"] == v["wall_clock"] == v["high_density_best"] == C.NOT_MEASURED
    d = data()
    d["tests"]["hybrid"]["lane_changes"] = lanes(0, float("nan"), float("nan"), float("nan"))
    assert verdicts(d)["lane_changes"] == C.NOT_MEASURED
    d = data()
    d["tests"]["combined"]["speed_change_share"] = None
    assert verdicts(d)["combined_speed_change"] == C.NOT_MEASURED
    d = data()
    d["train_density_max"] = 50.0  # no test density beyond the training range
    assert verdicts(d)["high_density_best"] == C.NOT_MEASURED


def test_convergence_step_of_a_step_curve():
    steps = np.arange(21) * 1e4
    curve = np.where(steps >= 4e4, 1.0, 0.0)
    assert C.convergence_step(steps, [curve]) == 4e4


def test_a_run_cut_short_while_rising_has_no_convergence_point():
    """Judged against its own last third, a curve still rising at the end would 'converge'
    in its final third; the plateau test finds no point."""
    steps = np.arange(0, 4e5 + 1, 1e4)
    rising = steps / 4e5
    assert np.isnan(C.convergence_step(steps, [rising]))


def test_convergence_step_does_not_depend_on_the_evaluation_interval():
    """A curve rising to its plateau by 2e5 steps converges at about 2e5 steps whether it
    is evaluated every 5e4 or every 1e4 steps (an EMA over evaluations would date it by
    the interval instead)."""
    for every in (1e4, 5e4):
        steps = np.arange(0, 4e5 + 1, every)
        curve = np.minimum(steps / 2e5, 1.0) + 0.01 * np.sin(steps)
        assert 1.5e5 <= C.convergence_step(steps, [curve, curve]) <= 2e5


def test_a_pair_lost_to_idm_says_by_which_reward_term():
    d = copy.deepcopy(data())
    opt, idm = d["tests"]["options"]["density"], d["tests"]["idm"]["density"]
    opt["reward_mean"]["mean"][1] = 0.69  # IDM/MOBIL: 0.7 at density 5
    opt |= {"cost_speed": {"mean": [0.0, 0.20, 0.0, 0.0]}, "cost_right": {"mean": [0.0] * 4}}
    idm |= {"cost_speed": {"mean": [0.0, 0.10, 0.0, 0.0]}, "cost_right": {"mean": [0, 0.09, 0, 0]}}
    row = next(r for r in C.claims(d) if "beats IDM" in r["claim"])
    assert row["verdict"] == C.FAILS
    assert "options at 5: -0.010 (speed -0.100, right +0.090)" in row["measured"]


def _row(d, name):
    return dict(zip(NAMES, C.claims(d), strict=True))[name]


def test_a_failing_row_says_why_and_a_holding_one_does_not():
    assert not any("why" in r["measured"] for r in C.claims(data()))
    d = copy.deepcopy(data())
    d["training"]["continuous"]["final_scores"] = [0.9555, 0.9545]  # leads hybrid, tighter
    for s, cost in (("hybrid", 0.05), ("continuous", 0.01)):
        d["tests"][s]["density"]["cost_speed"] = {"mean": [cost] * 4}
    row = _row(d, "hybrid_best")
    assert row["verdict"] == C.FAILS
    assert "continuous leads hybrid by 0.110" in row["measured"]
    assert "inside the training range [3, 8], [5.0]: +0.000 (speed -0.040)" in row["measured"]
    assert "continuous has the smallest spread" in row["measured"]


def test_high_density_loss_says_by_which_reward_term():
    d = copy.deepcopy(data())
    d["tests"]["options"]["density"]["reward_mean"]["mean"] = [0.9, 0.85, 0.9, 0.9]
    d["tests"]["options"]["density"]["cost_following"] = {"mean": [0.0] * 4}
    d["tests"]["hybrid"]["density"]["cost_following"] = {"mean": [0.0, 0.0, 0.1, 0.1]}
    row = _row(d, "high_density_best")
    assert row["verdict"] == C.FAILS
    assert "hybrid against options: -0.115 (following -0.100)" in row["measured"]
    assert "continuous against options" in row["measured"]


def test_a_wall_clock_miss_says_which_phases_carry_it():
    d = copy.deepcopy(data())
    d["training"]["hybrid"]["train_wall_s"] = 300.0
    phases = {"episodes": 60.0, "evaluations": 20.0, "checkpoints": 10.0}
    d["units"] = {
        f"train-{s}-g{g}": {"phases_s": {k: v * f for k, v in phases.items()}}
        for s, f in (("continuous", 1.0), ("options", 1.1), ("combined", 1.2), ("hybrid", 3.0))
        for g in (0, 1)
    } | {"test-hybrid": {"unit_wall_s": 5.0}}
    row = _row(d, "wall_clock")
    assert row["verdict"] == C.FAILS
    assert "hybrid: episodes +200%, evaluations +200%, checkpoints +200%" in row["measured"]
    assert "options: episodes +10%" in row["measured"]


def test_a_rough_hybrid_speed_says_where_its_jerk_is():
    d = copy.deepcopy(data())
    o = overtaking("steps")
    t = np.asarray(o["t"])
    o["d"] = np.where(t > 15.0, 0.7 * (t - 15.0), 0.0).clip(0, 3.6).tolist()  # 0.7 m/s
    d["tests"]["hybrid"]["overtaking"] = o
    row = _row(d, "velocity_profiles")
    assert row["verdict"] == C.FAILS
    part = row["measured"].split("hybrid ")[-1]
    inside, outside = (float(x) for x in part.split(" m/s^3")[0].split(" / "))
    assert inside > 0 and outside > 0  # jumps both before and during its lane change
    assert "continuous is smoothest" in row["measured"]


def test_every_row_quotes_the_sentence_it_reads():
    rows = C.claims(data())
    assert set(C.PAPER) == set(NAMES)
    assert all(r["paper"] == C.PAPER[n] and r["paper"] for r, n in zip(rows, NAMES, strict=True))


@pytest.mark.skipif(paper_tex() is None, reason="the paper's LaTeX source is not here")
def test_the_quoted_sentences_are_verbatim_from_the_paper():
    tex = " ".join(paper_tex().read_text().split())
    for name, quote in C.PAPER.items():
        for part in quote.split(" [...] "):
            assert part in tex, (name, part)


@pytest.mark.parametrize("share", [5 / 12, 0.45, 0.5, 0.55, 7 / 12])
def test_about_half_accepts_a_share_inside_the_band(share):
    d = data()
    d["tests"]["combined"]["speed_change_share"] = share
    assert verdicts(d)["combined_speed_change"] == C.HOLDS


@pytest.mark.parametrize("share", [0.01, 0.307, 0.41, 0.59, 0.9])
def test_about_half_rejects_a_share_outside_the_band(share):
    d = data()
    d["tests"]["combined"]["speed_change_share"] = share
    row = _row(d, "combined_speed_change")
    assert row["verdict"] == C.FAILS
    assert ("below the band" if share < 0.5 else "above the band") in row["measured"]


def test_the_right_lane_row_compares_the_setups_above_the_training_range_only():
    d = data()  # every policy's share falls; options and combined stay higher above 8
    for s in ("options", "combined"):
        d["tests"][s]["density"]["right_lane_share"]["mean"] = [0.2, 0.2, 0.6, 0.6]
    assert verdicts(d)["right_lane_less"] == C.HOLDS  # below them at 12 and 20 (0.45)
    d["tests"]["combined"]["density"]["right_lane_share"]["mean"] = [0.9, 0.9, 0.44, 0.44]
    row = _row(d, "right_lane_less")
    assert row["verdict"] == C.FAILS  # combined now lower than continuous above the range
    assert "continuous 0.450 is not below combined 0.440" in row["measured"]
    d["train_density_max"] = 50.0
    assert verdicts(d)["right_lane_less"] == C.NOT_MEASURED


def test_the_training_range_has_two_ends():
    d = data()
    assert C.training_range(d)[:2] == (3.0, 8.0)
    del d["train_density_min"]  # an archive from before the field: its training config
    d["sweep"] = {"train": {"env": {"density_min": 3.0, "density_max": 8.0}}}
    assert C.training_range(d) == (3.0, 8.0, "sweep.train.env.density_min, train_density_max")
    d["sweep"] = {"train": {"density_min": 2.0}}  # a config from before its env section
    assert C.training_range(d)[0] == 2.0
    del d["sweep"]
    assert C.training_range(d) == (None, 8.0, "density_min unknown, train_density_max")


def test_density_1_is_outside_a_3_to_8_training_range_and_an_unknown_end_is_said():
    d = copy.deepcopy(data())
    d["training"]["continuous"]["final_scores"] = [0.9555, 0.9545]  # leads hybrid
    row = _row(d, "hybrid_best")
    assert "[5.0]" in row["measured"] and "[1.0, 5.0]" not in row["measured"]
    del d["train_density_min"]
    row = _row(d, "hybrid_best")
    assert row["verdict"] == C.FAILS
    assert "the training range is [?, 8] (density_min unknown" in row["measured"]
    assert "no comparison at the test densities inside it" in row["measured"]
