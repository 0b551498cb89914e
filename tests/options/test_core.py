"""Option targets, Safe, initiation and termination (paper, Table 1) on hand-built states."""

import jax
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis.strategies import floats

import optdrive
from optdrive.options import core
from optdrive.options.core import LL, LR, VD, VI, E, M, OptionParams
from optdrive.sim import SimConfig

from ..sim.helpers import build

ENV = optdrive.make(config=SimConfig(road="straight", n_vehicles=4, scenario="overtaking"))
P, OP = ENV.default_params, OptionParams()
FAR = {"s": 1500.0, "lane": 0, "v": 20.0}  # keeps the state at N = 4 without interfering


@jax.jit
def _status(state):
    state = ENV.with_bounds(state, P)
    return core.status(ENV.road, P, OP, state, ENV.config.d_max)


def status_of(vehicles):
    return jax.tree_util.tree_map(np.asarray, _status(build(ENV.road, vehicles, n=4)))


@pytest.mark.parametrize(
    "d, lane_left, lane_right",
    [
        (1.8, 5.4, 1.8),  # centred, rightmost lane: no lane to the right, c_-1 = c_0
        (5.4, 9.0, 1.8),  # centred, middle lane
        (9.0, 9.0, 5.4),  # centred, leftmost lane
        (2.3, 5.4, 1.8),  # off-centre left of the centre: the right target is its own centre
        (6.0, 9.0, 5.4),
        (4.9, 5.4, 1.8),  # right of the centre: the left target is its own lane's centre
    ],
)
def test_lane_change_targets(d, lane_left, lane_right):
    st = status_of([{"s": 0.0, "d": d, "v": 25.0}, FAR])
    assert st.d_t[LL] == pytest.approx(lane_left, abs=1e-4)
    assert st.d_t[LR] == pytest.approx(lane_right, abs=1e-4)
    for o in (E, M, VD, VI):
        assert st.d_t[o] == pytest.approx(d, abs=1e-4)  # lateral part inactive / kept
    # a lane change is possible only where its target is at least eps_c away
    assert st.available[LL] == (abs(lane_left - d) >= OP.eps_c)
    assert st.available[LR] == (abs(lane_right - d) >= OP.eps_c)


@pytest.mark.parametrize(
    "v, down, up",
    [
        (25.3, 24.0, 26.0),
        (24.0, 22.0, 26.0),
        (0.5, 0.0, 2.0),
        (23.995, 22.0, 26.0),  # within eps_v of 24 counts as 24: the next multiples
        (24.005, 22.0, 26.0),
        (23.985, 22.0, 24.0),  # farther than eps_v: 24 is still ahead
        (0.005, 0.0, 2.0),  # never below standstill
    ],
)
def test_velocity_targets(v, down, up):
    st = status_of([{"s": 0.0, "lane": 1, "v": v}, FAR])
    assert st.v_t[VD] == pytest.approx(down) and st.v_t[VI] == pytest.approx(up)
    assert st.v_t[M] == pytest.approx(v) and st.v_t[LL] == pytest.approx(v)


def test_free_road_everything_available_primitives_terminate():
    st = status_of([{"s": 0.0, "lane": 1, "v": 25.0}, FAR])
    assert st.available.all()
    assert st.terminates[E] and st.terminates[M]
    assert st.reason[E] == core.PRIMITIVE and st.reason[M] == core.PRIMITIVE
    for o in (VD, VI, LL, LR):
        assert not st.terminates[o] and st.reason[o] == core.CONTINUES


def test_closing_in_on_a_slow_leader_leaves_only_braking():
    # 29.5 m/s: off the grid of multiples of delta_v, where a velocity change has arrived
    st = status_of([{"s": 0.0, "lane": 0, "v": 29.5}, {"s": 25.0, "lane": 0, "v": 10.0}, FAR])
    assert st.available[E]
    assert not st.available[M] and not st.available[VI] and not st.available[VD]
    assert st.terminates[VD] and st.reason[VD] == core.UNSAFE
    # emergency targets: brake as hard as allowed, keep the lateral position
    assert st.v_t[E] < 29.5 - 5.0


def test_lane_change_unsafe_with_a_vehicle_alongside():
    st = status_of([{"s": 0.0, "lane": 0, "v": 25.0}, {"s": 2.0, "lane": 1, "v": 25.0}, FAR])
    assert not st.safe[LL] and not st.available[LL]
    assert st.terminates[LL] and st.reason[LL] == core.UNSAFE
    # far enough behind in the target lane, and not faster: safe again
    st = status_of([{"s": 0.0, "lane": 0, "v": 25.0}, {"s": -60.0, "lane": 1, "v": 25.0}, FAR])
    assert st.available[LL]


def test_lane_change_unsafe_when_a_fast_vehicle_approaches_in_the_target_lane():
    """Safe checks the states between now and the target, not only the current one."""
    st = status_of([{"s": 0.0, "lane": 0, "v": 20.0}, {"s": -25.0, "lane": 1, "v": 32.0}, FAR])
    assert not st.available[LL]


def test_too_slow_for_a_lane_change():
    st = status_of([{"s": 0.0, "lane": 1, "v": 2.0}, FAR])
    assert not st.available[LL] and not st.available[LR]
    assert st.terminates[LL] and st.reason[LL] == core.TOO_SLOW


def test_velocity_changes_end_on_the_grid_of_multiples():
    """Within eps_v of a multiple of delta_v a velocity change has arrived (either
    direction); one started there targets the next multiple, so it is open."""
    st = status_of([{"s": 0.0, "lane": 1, "v": 24.005}, FAR])
    for o in (VD, VI):
        assert st.terminates[o] and st.reason[o] == core.REACHED
        assert st.available[o] and abs(st.v_t[o] - 24.005) > 1.9
    st = status_of([{"s": 0.0, "lane": 1, "v": 24.5}, FAR])
    assert not st.terminates[VD] and not st.terminates[VI]


@given(st_v=floats(0.0, 40.0))
@settings(max_examples=200, deadline=None)
def test_velocity_targets_move_the_speed(st_v):
    """From any speed the velocity changes target a multiple of delta_v at least eps_v
    away in their direction (never one reached at once): repeated, they keep changing it."""
    st = status_of([{"s": 0.0, "lane": 1, "v": st_v}, FAR])
    up, down = float(st.v_t[VI]), float(st.v_t[VD])
    assert up - st_v > OP.eps_v - 1e-5 and up % OP.delta_v == pytest.approx(0.0, abs=1e-4)
    if st_v > OP.eps_v + 1e-5:
        assert st_v - down > OP.eps_v - 1e-5
    assert down >= 0.0


@pytest.mark.parametrize("side, d, target", [(LL, 5.37, 5.4), (LR, 5.43, 5.4)])
def test_lane_change_arriving_at_the_centre_terminates(side, d, target):
    """3 cm short of the new lane's centre the target is still that centre (not the next
    lane): the option ends there as target reached."""
    st = status_of([{"s": 0.0, "d": d, "v": 25.0}, FAR])
    assert st.d_t[side] == pytest.approx(target, abs=1e-4)
    assert st.terminates[side] and st.reason[side] == core.REACHED
    # it may start again there: it re-centres and ends, after which the next lane is next
    assert st.available[side]
    centred = status_of([{"s": 0.0, "d": 5.405, "v": 25.0}, FAR])
    assert abs(centred.d_t[side] - 5.4) == pytest.approx(3.6, abs=1e-2)


def test_target_is_constant_across_the_lane_marking():
    for d in (2.0, 3.0, 3.59, 3.61, 4.5, 5.3):
        st = status_of([{"s": 0.0, "d": d, "v": 25.0}, FAR])
        assert st.d_t[LL] == pytest.approx(5.4, abs=1e-4)


def _safe_reference(road, params, oparams, state, v_t, d_t, d_max):
    """Safe as defined: new bounds at every interpolated state of every option."""
    from optdrive.sim.safety import ego_bounds

    lam = np.linspace(0.0, 1.0, oparams.n_interp)
    out = []
    for o in range(core.N_OPTIONS):
        ok = True
        for la in lam:
            v = state.v[0] + la * (v_t[o] - state.v[0])
            d = state.d[0] + la * (d_t[o] - state.d[0])
            moved = state.replace(v=state.v.at[0].set(v), d=state.d.at[0].set(d))
            lo_v, hi_v, lo_d, hi_d = (float(x) for x in ego_bounds(road, params, moved, d_max))
            ok &= lo_v - 1e-4 <= float(v_t[o] - v) <= hi_v + 1e-4
            ok &= lo_d - 1e-4 <= float(d_t[o] - d) <= hi_d + 1e-4
        out.append(ok)
    return np.array(out)


@pytest.mark.slow  # compiles Safe per option subset
def test_safe_reuses_cached_bounds_exactly_and_checks_only_the_options_asked_for():
    """On states of a dense curved road: Safe of every option equals the definition (every
    interpolated state's bounds recomputed); asked for a subset, the subset is unchanged
    and the rest read unsafe."""
    env = optdrive.make(config=SimConfig(n_vehicles=50))
    p = env.default_params.replace(density_min=10.0, density_max=10.0)
    step = jax.jit(env.step)
    hits = 0
    for k in range(6):
        key = jax.random.PRNGKey(k)
        obs, st = env.reset(key, p)
        for t in range(8 * k):
            action = jax.random.uniform(jax.random.fold_in(key, t), (2,), minval=-1, maxval=1)
            obs, st, *_ = step(jax.random.fold_in(key, 100 + t), st, action, p)
        v_t, d_t = core.targets(env.road, OP, st)
        full = np.asarray(core.safe(env.road, p, OP, st, v_t, d_t, env.config.d_max))
        ref = _safe_reference(env.road, p, OP, st, v_t, d_t, env.config.d_max)
        np.testing.assert_array_equal(full, ref)
        lat = np.asarray(core.safe(env.road, p, OP, st, v_t, d_t, env.config.d_max, (M, LL, LR)))
        np.testing.assert_array_equal(lat[[M, LL, LR]], full[[M, LL, LR]])
        assert not lat[[E, VD, VI]].any()
        hits += int((~full[1:]).any())
    assert hits > 0  # some option was unsafe somewhere: the comparison has teeth


@pytest.mark.parametrize("chunks", [1, 3, 16])
def test_safe_is_the_same_for_any_chunking_of_its_target_states(monkeypatch, chunks):
    """SAFE_CHUNKS only splits the loop over the target states (3: uneven chunks of the
    16 states, 16: one state per chunk): Safe's flags equal the definition's."""
    env = optdrive.make(config=SimConfig(n_vehicles=50))
    p = env.default_params.replace(density_min=10.0, density_max=10.0)
    monkeypatch.setattr(core, "SAFE_CHUNKS", chunks)
    hits = 0
    for k in range(3):
        _, st = env.reset(jax.random.PRNGKey(10 + k), p)
        v_t, d_t = core.targets(env.road, OP, st)
        got = np.asarray(core.safe(env.road, p, OP, st, v_t, d_t, env.config.d_max))
        ref = _safe_reference(env.road, p, OP, st, v_t, d_t, env.config.d_max)
        np.testing.assert_array_equal(got, ref)
        hits += int((~got[1:]).any())
    assert hits > 0  # some option was unsafe somewhere: the comparison has teeth
