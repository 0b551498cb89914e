"""The reward's keep-right rule: which states leave the lane on the right open, by hand."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from optdrive.sim import EnvParams, SimConfig
from optdrive.sim.config import validate_params
from optdrive.sim.env import Env
from optdrive.sim.reward import penalties, right_lane_open
from optdrive.sim.road import make_road

from .helpers import build

CFG = SimConfig(road="straight", n_vehicles=4)
ROAD = make_road(CFG)
P = EnvParams(density_min=0.0, density_max=0.0)  # headway target 2 s
LEN = 4.5  # every vehicle of `build`


def _open(others, ego_lane=1, ego_v=30.0):
    ego = {"s": 500.0, "lane": ego_lane, "v": ego_v}
    state = build(ROAD, [ego, *others], n=CFG.n_vehicles)
    return bool(right_lane_open(ROAD, P, state))


@pytest.mark.parametrize(
    ("gap", "v", "is_open"),
    [
        (50.0, 20.0, False),  # ahead, under 2 s x the ego's 30 m/s = 60 m
        (70.0, 20.0, True),
        (0.0, 20.0, False),  # alongside
        (-30.0, 20.0, False),  # behind, under 2 s x its own 20 m/s = 40 m
        (-50.0, 20.0, True),
        (-50.0, 30.0, False),  # behind and as fast as the ego: 60 m needed
    ],
)
def test_a_vehicle_on_the_right_closes_the_lane_within_the_headway_target(gap, v, is_open):
    # gap: the bumper gap, + ahead of the ego, - behind it; 0: side by side
    s = 500.0 + np.sign(gap) * (abs(gap) + LEN)
    assert _open([{"s": s, "lane": 0, "v": v}]) is is_open


def test_only_the_lane_directly_right_counts():
    beside = {"s": 500.0, "v": 20.0}
    assert _open([{**beside, "lane": 2}])  # on the left: the right lane is free
    assert not _open([{**beside, "lane": 1}], ego_lane=2)
    assert _open([{**beside, "lane": 0}], ego_lane=2)  # two lanes right: lane 1 is free
    assert _open([{**beside, "lane": 1}], ego_lane=0)  # the rightmost lane: nothing to its right


def test_invalid_slots_do_not_close_the_lane():
    state = build(ROAD, [{"s": 500.0, "lane": 1}, {"s": 500.0, "lane": 0}], n=4)
    assert not bool(right_lane_open(ROAD, P, state))
    state = state.replace(valid=state.valid.at[1].set(False))
    assert bool(right_lane_open(ROAD, P, state))


def test_the_rule_zeroes_p_r_only_where_the_right_lane_is_closed():
    v, gap = jnp.full(3, 30.0), jnp.full(3, 150.0)
    d = jnp.array([ROAD.lane_center(1), ROAD.lane_center(1), ROAD.lane_center(2)])
    right_open = jnp.array([True, False, False])
    literal = penalties(ROAD, P.replace(keep_right_rule=0.0), v, d, gap, right_open)["p_r"]
    np.testing.assert_allclose(literal, [0.5, 0.5, 1.0], atol=1e-6)  # position alone
    ruled = penalties(ROAD, P.replace(keep_right_rule=1.0), v, d, gap, right_open)["p_r"]
    np.testing.assert_allclose(ruled, [0.5, 0.0, 0.0], atol=1e-6)


def test_the_env_rewards_by_the_rule_it_is_given():
    env = Env(CFG, P)
    state = build(ROAD, [{"s": 500.0, "lane": 1, "v": 30.0}, {"s": 520.0, "lane": 0}], n=4)
    state = env.with_bounds(state, P)
    step = jax.jit(env.step_env)
    p_r = {}
    for rule in (0.0, 1.0):
        *_, info = step(jax.random.PRNGKey(0), state, jnp.zeros(2), P.replace(keep_right_rule=rule))
        p_r[rule] = float(info["p_r"])
    assert p_r[0.0] == pytest.approx(0.5, abs=0.01) and p_r[1.0] == 0.0


def test_a_rule_other_than_0_or_1_is_refused_by_name():
    with pytest.raises(ValueError, match="keep_right_rule"):
        validate_params(CFG, P.replace(keep_right_rule=0.5))
