"""research.diagnose: its scripted drivers, lane-change reasons, policies and tables (issue 17)."""

import json

import jax
import numpy as np
import pytest

from optdrive.options.hierarchy import HierarchicalEnv
from optdrive.sim import SimConfig
from optdrive.sim.env import Env
from research.diagnose import (
    REASONS,
    ChoiceAt,
    _FirstChoice,
    blocked_markdown,
    lane_change_reasons,
    main,
    returns_to_go,
)

OT = Env(SimConfig(scenario="overtaking", n_vehicles=4))
HE = HierarchicalEnv(OT, "options")


@pytest.mark.slow  # compiles the scripted drivers' rollouts (overtaking, training traffic)
def test_the_diagnosis_at_a_tiny_budget(tmp_path):
    """`python -m research.diagnose` (sections 1-3) at the smallest budget that keeps the
    overtaking benchmark whole: the overtake script passes the slow car, returns to the
    right lane and beats following, which never leaves the right lane."""
    res = main(
        ["--out", str(tmp_path), "--episodes", "2", "--steps", "20", "--densities", "1",
         "--train-density-min", "1", "--train-density-max", "2"]
    )  # fmt: skip
    on_disk = json.loads((tmp_path / "diagnosis.json").read_text())
    assert on_disk["overtaking"] == res["overtaking"]
    assert (tmp_path / "diagnosis.md").read_text().startswith("# Diagnosis")
    follow, over = res["overtaking"]["follow"], res["overtaking"]["overtake"]
    assert over["passed_and_returned"] and not follow["passed_and_returned"]
    assert follow["lane_changes"] == 0 and over["lane_changes"] >= 2 * 4  # out and back
    assert follow["collisions"] == 0 and over["collisions"] == 0
    assert over["return_mean"] > follow["return_mean"]
    assert len(res["training_states"]["follow"]["returns"]) == 2
    a = res["densities"]["1.0"]["availability_following"]["all"]
    assert a["decision_states"] > 0
    assert sum(a["lane_left"].values()) == pytest.approx(1.0)  # a reason for every state


def test_returns_to_go_discounts_the_rest_of_the_episode():
    r = np.array([[1.0, 1.0, 1.0, 0.0], [0.0, 0.0, 0.0, 2.0]])
    g = returns_to_go(r, 0.5)
    np.testing.assert_allclose(g[0], [1.75, 1.5, 1.0, 0.0])
    np.testing.assert_allclose(g[1], [0.25, 0.5, 1.0, 2.0])


@pytest.mark.parametrize("choice", [1, 4])  # maintain, lane_left: both open at the start
def test_first_choice_policy_takes_its_choice_in_the_first_state_only(choice):
    from optdrive.agents.config import AgentConfig
    from optdrive.agents.greedy import GreedyPolicy
    from optdrive.agents.registry import make_learner

    lrn = make_learner("options", AgentConfig(), OT.obs_size)
    ls = lrn.init(jax.random.PRNGKey(3))
    params = OT.default_params
    obs, hs = HE.reset(jax.random.PRNGKey(0), params)
    assert bool(hs.mask[choice])
    key = jax.random.PRNGKey(1)
    first, greedy = _FirstChoice(lrn), GreedyPolicy(lrn)
    greedy_now = int(greedy.act(key, hs, obs, ls, params))
    other = 4 if greedy_now != 4 else 1
    assert int(first.act(key, hs, obs, (ls, choice), params)) == choice
    assert int(first.act(key, hs, obs, (ls, other), params)) == other
    later = hs.replace(sim=hs.sim.replace(t=hs.sim.t + 5))
    assert int(first.act(key, later, obs, (ls, other), params)) == greedy_now
    closed = hs.replace(mask=hs.mask.at[other].set(False))  # not open: the greedy choice
    assert int(first.act(key, closed, obs, (ls, other), params)) == int(
        greedy.act(key, closed, obs, ls, params)
    )


def test_a_lane_change_may_start_while_braking_behind_a_close_slow_leader():
    """40 m behind the benchmark's 20 m/s car at 30 m/s the ego must brake: lane_left
    targets the speed the bounds allow (not v) and is open; lane_right has no lane."""
    _, hs = HE.reset(jax.random.PRNGKey(0), OT.default_params)
    sim = hs.sim
    moved = sim.replace(s=sim.s.at[1].set(40.0))  # 40 m ahead: the bound says brake
    hs = hs.replace(sim=OT.with_bounds(moved, OT.default_params))
    hs = hs.replace(status=HE._status(hs.sim, OT.default_params))
    dv_hi = float(hs.sim.bounds[1])
    assert dv_hi < 0.0
    assert float(hs.status.v_t[4]) == pytest.approx(float(hs.sim.v[0]) + dv_hi)  # lane_left
    why = np.asarray(lane_change_reasons(HE, hs))
    assert REASONS[why[0]] == "open" and REASONS[why[1]] == "no_lane"


@pytest.mark.slow  # trains a run first (66 s on 2 busy cores)
def test_training_runs_section_reads_lane_changes_and_lateral_q(tmp_path):
    """Section 4 on a tiny options run: counts per seed agree with episodes.csv, one row
    of Q-values (seeds x e, m, ll, lr) per evaluated episode."""
    from optdrive.train.logs import read_csv
    from optdrive.train.run import train_run
    from research.diagnose import (
        critic_against_returns,
        lane_changes_in_training,
        lateral_q,
    )
    from tests.train.conftest import tiny

    out = tmp_path / "run"
    train_run(tiny("options"), out, progress=False)
    lc = lane_changes_in_training(out)
    rows = read_csv(out / "episodes.csv")
    for seed, s in lc["seeds"].items():
        mine = [r for r in rows if int(r["seed"]) == int(seed)]
        assert s["all"][0] == sum(int(r["lc_started_explore"]) for r in mine)
        assert s["all"][1] == sum(int(r["lc_started_greedy"]) for r in mine)
    c = critic_against_returns(out, episodes=2, steps=60, horizon=20)
    for where in ("overtaking", "training"):
        share = np.asarray(c[where]["open_share"])  # (seeds, 6)
        assert share.shape == (2, 6) and (share[:, 0] == 1.0).all()  # emergency: always
        mc = np.asarray(c[where]["mc"])
        assert np.isfinite(mc[share > 0]).all() and np.isnan(mc[share == 0]).all()
        assert (np.abs(mc[share > 0]) <= 60).all()  # |r| <= 1 for 60 steps
    assert np.isfinite(c["training"]["greedy_v_minus_return"]).all()
    q = lateral_q(out)
    assert q["episodes"] == [0, 1, 2, 3]
    assert np.asarray(q["q"]).shape == (4, 2, 4)
    assert np.isfinite(np.asarray(q["q"])).all()


@pytest.mark.parametrize("setup", ["combined", "hybrid"])  # several lane-left choices; mu
def test_lane_left_at_forces_a_lane_left_choice_at_its_step_only(setup):
    """At step t_force the policy takes the learner's best open choice whose lateral part
    is lane_left (hybrid: with the greedy speed parameter); at any other step, or with
    t_force = -1, exactly the greedy action."""
    from optdrive.agents.config import AgentConfig
    from optdrive.agents.greedy import GreedyPolicy
    from optdrive.agents.registry import make_learner
    from optdrive.options.modes import get_mode

    he = HierarchicalEnv(OT, setup)
    lrn = make_learner(setup, AgentConfig(), OT.obs_size)
    ls = lrn.init(jax.random.PRNGKey(3))
    params = OT.default_params
    obs, hs = he.reset(jax.random.PRNGKey(0), params)
    names = get_mode(setup).choice_names
    is_ll = jax.numpy.asarray([n.endswith("lane_left") for n in names])
    assert bool((hs.mask & is_ll).any())  # open at the benchmark's start
    key, pol, greedy = jax.random.PRNGKey(1), ChoiceAt(lrn), GreedyPolicy(lrn)
    g = greedy.act(key, hs, obs, ls, params)
    forced = pol.act(key, hs, obs, (ls, 0, is_ll), params)
    f_disc = forced[1] if setup == "hybrid" else forced
    assert names[int(f_disc)].endswith("lane_left") and bool(hs.mask[int(f_disc)])
    q = np.asarray(lrn.choice_values(ls, obs))
    open_ll = np.flatnonzero(np.asarray(hs.mask & is_ll))
    assert int(f_disc) == open_ll[np.argmax(q[open_ll])]
    for t_force in (-1, 7):
        a = pol.act(key, hs, obs, (ls, t_force, is_ll), params)
        for x, y in zip(jax.tree_util.tree_leaves(a), jax.tree_util.tree_leaves(g), strict=True):
            np.testing.assert_array_equal(np.asarray(x), np.asarray(y))
    if setup == "hybrid":  # the speed parameter stays the greedy one
        np.testing.assert_array_equal(np.asarray(forced[0]), np.asarray(g[0]))


def _blocked_row(**other):
    """A section-6 row of two forced states: forced minus greedy is +1 on speed (reward
    gained) and -2 / -1.5 on the right-lane term (discounted / per step)."""
    window = {
        "reward_mean": [0.5, 0.5],
        "speed_mean": [20.0, 20.0],
        "cost_speed": [0.2, 0.2],
        "cost_right": [0.0, 0.0],
        "discounted_cost_speed": [3.0, 3.0],
        "discounted_cost_right": [0.0, 0.0],
        **{k: [0.0, 0.0] for k in other},
    }
    forced = {**window, "reward_mean": [0.45, 0.45], "cost_speed": [0.15, 0.15]}
    forced |= {"cost_right": [0.1, 0.1], "discounted_cost_right": [2.0, 2.0]}
    forced |= {"discounted_cost_speed": [2.0, 2.0], **{k: [v, v] for k, v in other.items()}}
    return {
        "setup": "options",
        "density": 8.0,
        "keep_right_rule": 0.0,
        "left_free": False,
        "qualifying_share_of_decisions": 0.2,
        "greedy_takes_lane_left": 0.01,
        "forced_states": 2,
        "q_minus_greedy": [-1.0, -1.0],
        "mc_minus_greedy": [-1.0, -1.0],
        "window_greedy": window,
        "window_forced": forced,
    }


def test_blocked_table_rescores_the_right_lane_term_under_the_other_rule():
    # under the other rule the pass costs 0.5 (discounted) and 0.02 per step instead of
    # 2 and 0.1: the return gap -1 becomes -1 + 2 - 0.5 = +0.5, the reward gap -0.05 + 0.08
    row = _blocked_row(other_rule_discounted_cost_right=0.5, other_rule_cost_right=0.02)
    line = blocked_markdown([row], 1000)[-1]
    assert line.startswith("| options @ 8 (0) |")
    assert line.endswith("| +0.50 (100 %), +0.0300 (100 %) |")
    older = blocked_markdown([_blocked_row()], 1000)[-1]  # written before the rule existed
    assert older.endswith("| - |")
