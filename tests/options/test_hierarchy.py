"""The master-action interfaces (the paper's four, flex and cruise): masks, overrides,
active options, target speeds, safety."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import optdrive
from optdrive.options import core
from optdrive.options.core import LL, VD, VI, E, M
from optdrive.options.hierarchy import MODES, HierarchicalEnv
from optdrive.rollout import RandomPolicy, rollout
from optdrive.sim import SimConfig

from ..sim.helpers import build

ROAD_ENV = optdrive.make(config=SimConfig(road="straight", n_vehicles=4, scenario="overtaking"))
P = ROAD_ENV.default_params
FAR = {"s": 1500.0, "lane": 0, "v": 20.0}


def hier_state(h, vehicles, active=(-1, -1)):
    # one compiled program per mode (loaded from the session's compile cache after the
    # first), not a few hundred op-by-op compiles
    @jax.jit
    def make(state, active):
        return h._hier_state(h.env.with_bounds(state, P), active, P)

    return make(build(h.env.road, vehicles, n=4), jnp.array(active, jnp.int32))


@pytest.mark.slow  # compiles its own env programs
def test_options_mask_keeps_a_running_option_and_overrides():
    h = HierarchicalEnv(ROAD_ENV, "options")
    hs = hier_state(h, [{"s": 0.0, "lane": 0, "v": 25.0}, FAR], active=(VI, VI))
    mask = np.asarray(h.action_mask(hs))
    assert mask.tolist() == [i == VI for i in range(6)]  # vi runs: only vi is open
    step = jax.jit(h.step_env)
    _, new, *_, info = step(jax.random.PRNGKey(0), hs, jnp.int32(LL), P)
    assert bool(info["option_overridden"]) and int(info["active_options"][0]) == VI
    _, new, *_, info = step(jax.random.PRNGKey(0), hs, jnp.int32(VI), P)
    assert not bool(info["option_overridden"])


@pytest.mark.slow  # compiles its own env programs
def test_options_choice_outside_mask_with_none_active_takes_emergency():
    h = HierarchicalEnv(ROAD_ENV, "options")
    # closing in on a slow leader with a car alongside: only the emergency option is open
    slow, beside = {"s": 25.0, "lane": 0, "v": 10.0}, {"s": 1.0, "lane": 1, "v": 30.0}
    hs = hier_state(h, [{"s": 0.0, "lane": 0, "v": 30.0}, slow, beside, FAR])
    assert np.asarray(h.action_mask(hs)).tolist() == [True] + [False] * 5
    _, _, *_, info = jax.jit(h.step_env)(jax.random.PRNGKey(0), hs, jnp.int32(VI), P)
    assert bool(info["option_overridden"]) and int(info["active_options"][0]) == E


def test_combined_mask_when_only_the_longitudinal_option_terminates():
    h = HierarchicalEnv(ROAD_ENV, "combined")
    # lane change left running (not terminated); maintain (primitive) terminates every step
    hs = hier_state(h, [{"s": 0.0, "lane": 0, "v": 25.0}, FAR], active=(M, LL))
    mask = np.asarray(h.action_mask(hs)).reshape(4, 4)  # rows: e, m, vd, vi; cols: e, m, ll, lr
    assert mask[:, 2].all() and not mask[:, [0, 1, 3]].any()
    # and the other way round: velocity change running, lateral maintain terminated
    hs = hier_state(h, [{"s": 0.0, "lane": 0, "v": 25.0}, FAR], active=(VD, M))
    mask = np.asarray(h.action_mask(hs)).reshape(4, 4)
    assert mask[2, :].tolist() == [True, True, True, False]  # no lane to the right of lane 0
    assert not mask[[0, 1, 3], :].any()


@pytest.mark.slow  # compiles its own env programs
def test_flex_interrupts_a_running_lane_change_and_hybrid_does_not():
    """Mid lane change (lane 0 -> 1, not terminated): hybrid keeps only the running option
    open, flex every available one; reversing it is a switch, which costs the learner's
    stored reward (never the environment's) and brings the ego back to its own centre."""
    ego = {"s": 0.0, "d": 2.6, "v": 25.0}  # 0.8 m left of lane 0's centre (1.8 m)
    hyb, flex = HierarchicalEnv(ROAD_ENV, "hybrid"), HierarchicalEnv(ROAD_ENV, "flex")
    assert np.asarray(hier_state(hyb, [ego, FAR], (-1, LL)).mask).tolist() == [0, 0, 1, 0]
    hs = hier_state(flex, [ego, FAR], (-1, LL))
    assert np.asarray(hs.mask).tolist() == [1, 1, 1, 1]  # e, m, ll, lr (lr: back to lane 0)
    step = jax.jit(flex.step_env)
    key = jax.random.PRNGKey(0)
    _, hs_on, r_on, *_, info_on = step(key, hs, (jnp.float32(0.0), jnp.int32(2)), P)
    _, hs_back, r_back, *_, info_back = step(key, hs, (jnp.float32(0.0), jnp.int32(3)), P)
    assert not bool(info_on["option_switched"]) and bool(info_back["option_switched"])
    assert int(info_back["active_options"][1]) == core.LR
    cost = flex.mode.deliberation_cost
    assert cost > 0
    assert float(flex.mode.learner_reward(r_back, info_back)) == pytest.approx(float(r_back) - cost)
    assert float(flex.mode.learner_reward(r_on, info_on)) == float(r_on)
    assert float(hs_back.sim.d[0]) < 2.6 < float(hs_on.sim.d[0])
    d, _, active, _ = _drive(flex, hs_back, (jnp.float32(0.0), jnp.int32(3)), 60)
    assert abs(d[-1] - 1.8) < 0.05 and d.min() >= 1.8 - 0.05  # back, without overshoot
    assert np.all(np.diff(d) <= 1e-4)


def test_cruise_tracks_its_target_speed_within_the_comfort_bounds():
    """On a free road, a held target speed is reached without overshoot, the acceleration
    never beyond +-2 m/s^2, its change at most accel / time_constant per second once the
    new target is asked (the step that asks it may jump), then held exactly; a lower target
    brings it down the same way. The lane is kept (maintain)."""
    h = HierarchicalEnv(ROAD_ENV, "cruise")
    mode, dt = h.mode, ROAD_ENV.config.dt
    hs = hier_state(h, [{"s": 0.0, "lane": 1, "v": 20.0}, FAR])
    jerk_on_the_way = []
    v0 = 20.0
    for v_star, steps in ((26.0, 200), (21.0, 200)):
        xk, vk = zip(*mode.speed_knots, strict=True)
        x = jnp.float32(np.interp(v_star / float(P.speed_limit), vk, xk))  # below the limit
        assert float(mode.target_speed(x, P)) == pytest.approx(v_star, abs=1e-4)
        hs, (d, v) = _hold(h, hs, (x, jnp.int32(1)), steps)
        path = np.concatenate([[v0], v])
        accel = np.diff(path) / dt
        assert np.abs(accel).max() <= mode.accel + 1e-3 and np.abs(accel).max() > 1.0
        jerk_on_the_way.append(np.abs(np.diff(accel[2:])).max() / dt)
        lo, hi = sorted((v0, v_star))
        assert path.min() >= lo - 1e-3 and path.max() <= hi + 1e-3  # no overshoot
        assert abs(v[-1] - v_star) < 0.01, (v_star, v[-1])
        np.testing.assert_allclose(d, 5.4, atol=1e-3)
        v0 = float(v[-1])
    assert max(jerk_on_the_way) <= mode.accel / mode.time_constant + 1e-2, jerk_on_the_way


def test_cruise_target_speed_is_the_limit_at_zero_and_monotone():
    mode, lim = MODES["cruise"], float(P.speed_limit)
    x = jnp.linspace(-1.5, 1.5, 61)
    v = np.asarray(jax.vmap(lambda x: mode.target_speed(x, P))(x))
    assert np.all(np.diff(v) >= 0)
    assert (v[0], v[30], v[-1]) == pytest.approx((0.0, lim, 1.5 * lim))
    near = np.abs(np.asarray(x)) <= 0.2 + 1e-6  # the plateau: exactly the limit
    inside = np.abs(np.asarray(x)) <= 1.0 + 1e-6
    assert np.abs(v[near] / lim - 1.0).max() <= 1e-6 and near.sum() == 9
    assert np.abs(v[inside & ~near] / lim - 1.0).min() > 0.02  # rising on both sides
    assert np.all(np.diff(v[inside & ~near]) > 0)
    xs = np.asarray(x)
    assert np.all(v[xs < -1] == 0.0) and v[xs > 1] == pytest.approx(1.5 * lim)  # clipped


def test_cruise_between_the_lanes_opens_only_the_lane_changes_that_are_available():
    """0.8 m left of lane 0's centre with no option running: hybrid opens all four lateral
    choices, cruise only the two lane changes (revert to lane 0's centre, go on to lane 1);
    centred, or too slow for a lane change, cruise opens what hybrid opens."""
    hyb, cru = HierarchicalEnv(ROAD_ENV, "hybrid"), HierarchicalEnv(ROAD_ENV, "cruise")
    for ego, want in (
        ({"s": 0.0, "d": 2.6, "v": 25.0}, [0, 0, 1, 1]),
        ({"s": 0.0, "lane": 0, "v": 25.0}, None),
        ({"s": 0.0, "d": 2.6, "v": 2.0}, None),  # below v_min: no lane change is available
    ):
        m_h = np.asarray(hier_state(hyb, [ego, FAR]).mask).tolist()
        m_c = np.asarray(hier_state(cru, [ego, FAR]).mask).tolist()
        assert m_c == (want or m_h), (ego, m_h, m_c)
    assert np.asarray(hier_state(hyb, [{"s": 0.0, "d": 2.6, "v": 25.0}, FAR]).mask).all()


def _hold(h, hs, choice, steps):
    """Keep choosing `choice` for `steps` steps: (final state, (d, v) after each step)."""

    def body(hs, k):
        _, hs2, *_ = h.step_env(k, hs, choice, P)
        return hs2, (hs2.sim.d[0], hs2.sim.v[0])

    keys = jax.random.split(jax.random.PRNGKey(0), steps)
    hs, dv = jax.jit(lambda hs: jax.lax.scan(body, hs, keys))(hs)
    return hs, tuple(np.asarray(a) for a in dv)


@pytest.mark.slow  # compiles its own env programs
def test_combined_actions_decode_per_direction():
    h = HierarchicalEnv(ROAD_ENV, "combined")
    hs = hier_state(h, [{"s": 0.0, "lane": 0, "v": 25.0}, FAR])
    _, new, *_, info = jax.jit(h.step_env)(jax.random.PRNGKey(0), hs, jnp.int32(4 * 3 + 2), P)
    assert np.asarray(info["active_options"]).tolist() == [VI, LL]
    assert not bool(info["option_overridden"])
    assert float(info["dv"]) > 0.0 and float(info["dd"]) > 0.0  # speeding up, moving left


def test_emergency_option_terminates_every_step_with_reason():
    h = HierarchicalEnv(ROAD_ENV, "options")
    hs = hier_state(h, [{"s": 0.0, "lane": 0, "v": 25.0}, FAR], active=(M, M))
    _, _, *_, info = jax.jit(h.step_env)(jax.random.PRNGKey(0), hs, jnp.int32(VD), P)
    assert int(info["termination_reason"][0]) == core.PRIMITIVE


DENSE = optdrive.make(config=SimConfig(n_vehicles=80))


@pytest.mark.slow  # each mode compiles its own rollout
@pytest.mark.parametrize("mode", MODES)
@settings(max_examples=3, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(seed=st.integers(0, 2**31 - 1), density=st.floats(2.0, 16.0))
def test_random_master_never_leaves_bounds_nor_collides(mode, seed, density):
    h = HierarchicalEnv(DENSE, mode)
    params = DENSE.default_params.replace(density_min=density, density_max=density)
    tr = _rollout_fn(h, mode)(jax.random.PRNGKey(seed), params)
    assert not np.asarray(tr.collision).any(), f"ego collision in mode {mode}"
    assert not np.asarray(tr.violation).any(), f"bounds left in mode {mode}"
    assert np.asarray(tr.alive).all()


_ROLLOUTS = {}


def _rollout_fn(h, mode, steps=400):
    if mode not in _ROLLOUTS:
        policy = RandomPolicy(mode)
        _ROLLOUTS[mode] = jax.jit(
            lambda k, p: rollout(h, policy, k, steps, params=p, autoreset=True)
        )
    return _ROLLOUTS[mode]


def _drive(h, hs, choice, steps):
    """Keep choosing `choice`; record (d, v, active, reason) after every step."""

    def body(hs, k):
        _, hs2, _, term, _, info = h.step_env(k, hs, choice, P)
        return hs2, (hs2.sim.d[0], hs2.sim.v[0], info["active_options"], info["termination_reason"])

    keys = jax.random.split(jax.random.PRNGKey(0), steps)
    return [np.asarray(x) for x in jax.jit(lambda hs: jax.lax.scan(body, hs, keys)[1])(hs)]


@pytest.mark.parametrize("v0", [30.0, 22.0])
def test_lane_change_option_in_the_env_is_comfortable(v0):
    """Through the whole stack (mask, option policy, sigma_pwl, controllers, RK4)."""
    h = HierarchicalEnv(ROAD_ENV, "options")
    hs = hier_state(h, [{"s": 0.0, "lane": 0, "v": v0}, FAR])
    d, v, active, reason = _drive(h, hs, jnp.int32(LL), 90)
    # info at step k says why the option of step k - 1 ended in the state step k starts from
    ended = np.flatnonzero(reason[:, 0] == core.REACHED)
    assert ended.size >= 1 and np.all(active[: ended[0], 0] == LL)
    n = ended[0]  # the option ran for steps 0 .. n - 1
    assert np.all(reason[:n, 0] == core.CONTINUES)
    duration = n * ROAD_ENV.config.dt
    assert 4.5 <= duration <= 5.5, duration
    path = np.concatenate([[1.8], d[:n]])
    assert np.all(np.diff(path) >= -1e-4)
    assert path.max() <= 5.4 + 0.05 and abs(path[-1] - 5.4) < 0.05
    acc = np.diff(path, 2) / ROAD_ENV.config.dt**2
    assert np.abs(acc).max() <= 1.5
    np.testing.assert_allclose(v[:n], v0, atol=1e-3)  # single options keep the speed


@pytest.mark.slow  # a rollout of its own length
def test_velocity_change_option_keeps_comfortable_acceleration():
    h = HierarchicalEnv(ROAD_ENV, "options")
    hs = hier_state(h, [{"s": 0.0, "lane": 1, "v": 20.0}, FAR])
    d, v, active, reason = _drive(h, hs, jnp.int32(VI), 40)
    n = np.flatnonzero(reason[:, 0] == core.REACHED)[0]
    path = np.concatenate([[20.0], v[:n]])
    accel = np.diff(path) / ROAD_ENV.config.dt
    assert accel.max() <= 2.0 + 1e-3 and accel.min() >= -1e-4
    assert path.max() <= 22.0 + 1e-4 and abs(path[-1] - 22.0) < 0.01
    assert reason[n, 0] == core.REACHED
    np.testing.assert_allclose(d[:n], 5.4, atol=1e-3)


@pytest.mark.parametrize(
    "mode, up, down",  # combined compiles an env of its own: slow
    [("options", VI, VD), pytest.param("combined", 4 * 3, 4 * 2, marks=pytest.mark.slow)],
)
def test_repeated_velocity_changes_keep_changing_the_speed(mode, up, down):
    """vel_up chosen again and again on a free road climbs multiple after multiple (a
    velocity change ends within eps_v of its multiple; one started there must target the
    next, not the one just reached), and vel_down descends the same way. In combined mode
    the pair is (velocity change, maintain lane): 4 i_v + i_d with i_d = 1."""
    h = HierarchicalEnv(ROAD_ENV, mode)
    step = jax.jit(h.step_env)
    for action, v0, beyond in (
        (up + (mode == "combined"), 16.0, 22.0),
        (down + (mode == "combined"), 24.0, 18.0),
    ):
        hs = hier_state(h, [{"s": 0.0, "lane": 1, "v": v0}, FAR])
        for t in range(60):  # 6 s: at most 2 m/s^2, so at least ~10 m/s of change
            _, hs, *_ = step(jax.random.PRNGKey(t), hs, jnp.int32(action), P)
        v = float(hs.sim.v[0])
        assert (v > beyond) if beyond > v0 else (v < beyond), (mode, action, v)
