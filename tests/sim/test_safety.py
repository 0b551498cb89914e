"""Safety bounds against a NumPy reference and the braking criterion; sigma_pwl."""

from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from optdrive.sim import EnvParams, SimConfig
from optdrive.sim.road import make_road
from optdrive.sim.safety import ego_bounds, gap_scale, sigma_pwl, sigma_pwl_inv
from optdrive.sim.scenarios import make_state

P = EnvParams()
CFG = SimConfig(n_vehicles=16)
ROAD = make_road(CFG)
DMAX = CFG.d_max


def random_state(rng, n=16):
    s = rng.uniform(0, 250.0, n)
    s[0] = 120.0
    d = rng.uniform(0.95, ROAD.width - 0.95, n)
    arrays = (
        s,
        d,
        rng.uniform(0, 35, n),
        rng.uniform(4, 5, n),
        rng.uniform(1.6, 2.1, n),
        rng.uniform(size=n) < 0.8,
        np.ones(n, np.int32),
        np.full(n, 30.0),
        np.zeros(n, np.int32),
    )
    arrays[5][0] = True
    state = make_state(ROAD, *(np.asarray(x) for x in arrays))
    # lane changes under way: target lanes and headings (lateral motion) of every kind
    return state.replace(
        target_lane=jnp.asarray(rng.integers(0, ROAD.n_lanes, n), jnp.int32),
        gamma=jnp.asarray(rng.uniform(-0.03, 0.03, n), jnp.float32),
    )


def reference_bounds(state):
    x = jax.tree_util.tree_map(lambda a: np.asarray(a, np.float64), state)
    b, xs, L = P.brake_b, P.x_safe, ROAD.length
    se, de, ve, le, we = x.s[0], x.d[0], x.v[0], x.length[0], x.width[0]
    v_hi = np.sqrt(2 * b * (DMAX - le / 2 - xs))
    v_lo, d_lo, d_hi = 0.0, we / 2 + P.margin_d, ROAD.width - we / 2 - P.margin_d
    for j in range(1, len(x.s)):
        if not x.valid[j]:
            continue
        ds = (x.s[j] - se) % L
        ds = (ds - L if ds > L / 2 else ds) * gap_scale(ROAD)
        if abs(ds) > DMAX:
            continue
        gap = abs(ds) - (le + x.length[j]) / 2
        half_w = (we + x.width[j]) / 2 + P.margin_d
        ahead = ds >= 0
        vf, vl = (ve, x.v[j]) if ahead else (x.v[j], ve)
        fails = min(gap, gap + (vl**2 - vf**2) / (2 * b)) < xs
        overlap = abs(x.d[j] - de) < half_w
        # about to share the band: its path to its target lane's centre, or where its
        # lateral speed takes it while the ego brakes to a stop, crosses the band
        target = (x.target_lane[j] + 0.5) * ROAD.lane_width
        reach = x.d[j] + x.v[j] * np.sin(x.gamma[j]) * ve / b
        entering = any(
            min(x.d[j], e) < de + half_w and max(x.d[j], e) > de - half_w for e in (target, reach)
        )
        if overlap or entering:
            if ahead:
                v_hi = min(v_hi, np.sqrt(max(0, 2 * b * (gap - xs) + x.v[j] ** 2)))
            else:
                v_lo = max(v_lo, np.sqrt(max(0, x.v[j] ** 2 - 2 * b * (gap - xs))))
        if overlap:
            if fails:  # inside its band: no lateral move towards it
                if x.d[j] > de:
                    d_hi = min(d_hi, max(x.d[j] - half_w, de))
                else:
                    d_lo = max(d_lo, min(x.d[j] + half_w, de))
            continue
        if fails:
            if x.d[j] > de:
                d_hi = min(d_hi, x.d[j] - half_w)
            else:
                d_lo = max(d_lo, x.d[j] + half_w)
    dv_hi = max(min(v_hi - P.margin_v, P.v_max) - ve, -ve)
    dv_lo = max((v_lo + P.margin_v if v_lo > 0 else 0.0) - ve, -ve)
    dv_lo = min(dv_lo, dv_hi)
    dd_lo, dd_hi = d_lo - de, d_hi - de
    if dd_lo > dd_hi:
        dd_lo = dd_hi = float(np.clip(0.0, dd_hi, dd_lo))
    return np.array([dv_lo, dv_hi, dd_lo, dd_hi])


_bounds = jax.jit(lambda st: jnp.stack(ego_bounds(ROAD, P, st, DMAX)))


@pytest.mark.parametrize("seed", range(12))
def test_bounds_match_reference(seed):
    state = random_state(np.random.default_rng(seed))
    np.testing.assert_allclose(np.asarray(_bounds(state)), reference_bounds(state), atol=2e-3)


_bounds_moved = jax.jit(lambda st, v, d: jnp.stack(ego_bounds(ROAD, P, st, DMAX, ego_vd=(v, d))))


@pytest.mark.parametrize("seed", range(6))
def test_bounds_with_the_ego_moved_equal_those_of_the_moved_state(seed):
    """ego_vd (how Safe moves the ego) gives the bounds of the state with the ego there."""
    rng = np.random.default_rng(100 + seed)
    state = random_state(rng)
    for v, d in zip(rng.uniform(0, 35, 4), rng.uniform(0.95, ROAD.width - 0.95, 4), strict=True):
        moved = state.replace(
            v=jnp.asarray(state.v).at[0].set(v), d=jnp.asarray(state.d).at[0].set(d)
        )
        want = np.asarray(_bounds(moved))
        np.testing.assert_array_equal(np.asarray(_bounds_moved(state, v, d)), want)
        np.testing.assert_allclose(want, reference_bounds(moved), atol=2e-3)


@settings(max_examples=60, deadline=None)
@given(seed=st.integers(0, 2**31 - 1))
def test_speed_upper_bound_satisfies_braking_criterion(seed):
    state = random_state(np.random.default_rng(seed))
    dv_lo, dv_hi, _, _ = np.asarray(_bounds(state))
    x = jax.tree_util.tree_map(np.asarray, state)
    vf = x.v[0] + dv_hi
    assert dv_lo <= dv_hi + 1e-6
    assert vf >= -1e-5 and vf <= P.v_max + 1e-4
    if vf <= 1e-4:
        return  # braking to standstill is always allowed
    L = ROAD.length
    for j in range(1, len(x.s)):
        ds = ((x.s[j] - x.s[0]) % L) * gap_scale(ROAD)
        overlap = abs(x.d[j] - x.d[0]) < (x.width[0] + x.width[j]) / 2
        if not x.valid[j] or not overlap or ds > DMAX:
            continue
        gap = ds - (x.length[0] + x.length[j]) / 2
        # the speed term of the criterion, with the margin to spare (a gap already below
        # x_safe is unsafe at any speed and is left to the bounds' other terms)
        crit = gap + (x.v[j] ** 2 - (vf + P.margin_v) ** 2) / (2 * P.brake_b)
        assert crit >= P.x_safe - 1e-2, (j, gap, vf, x.v[j])


def test_sigma_pwl_maps_ends_and_reference():
    lo, hi = jnp.array(-3.0), jnp.array(2.0)
    np.testing.assert_allclose(
        sigma_pwl(jnp.array([-1.0, 0.0, 1.0]), lo, hi), [-3, 0, 2], atol=1e-6
    )
    # 0 outside the bounds: the reference is clipped eps inside
    out = sigma_pwl(jnp.array([-1.0, 0.0, 1.0]), jnp.array(1.0), jnp.array(4.0))
    np.testing.assert_allclose(out, [1.0, 1.01, 4.0], atol=1e-6)
    x = jnp.linspace(-1, 1, 41)
    np.testing.assert_allclose(sigma_pwl_inv(sigma_pwl(x, lo, hi), lo, hi), x, atol=1e-5)
    assert float(sigma_pwl_inv(jnp.array(9.0), lo, hi)) == 1.0


def _pair(d_other, gap_s, v_ego=36.0, v_other=28.0):
    """The ego and one vehicle ahead at `gap_s` (m, centre to centre) and offset d_other."""
    n = 2
    arrays = (
        np.array([120.0, 120.0 + gap_s]),
        np.array([3.8, d_other]),
        np.array([v_ego, v_other]),
        np.full(n, 4.6),
        np.full(n, 1.9),
        np.ones(n, bool),
        np.ones(n, np.int32),
        np.full(n, 30.0),
        np.zeros(n, np.int32),
    )
    return make_state(ROAD, *(np.asarray(x) for x in arrays))


@pytest.mark.parametrize("side", [-1.0, 1.0])
def test_ego_inside_a_band_may_move_away_but_not_towards(side):
    """Tracking errors can take the ego a little past a lateral bound, into the band of a
    vehicle with which the braking criterion fails: the bounds then keep it from moving
    further towards that vehicle (they used to open that direction, as the vehicle no
    longer counted as a lateral obstacle) while speed is bounded as behind a leader."""
    half_w = 1.9 + P.margin_d
    inside = _pair(3.8 + side * (half_w - 0.01), gap_s=5.0)
    dv_lo, dv_hi, dd_lo, dd_hi = np.asarray(_bounds(inside))
    towards, away = (dd_hi, dd_lo) if side > 0 else (-dd_lo, -dd_hi)
    assert towards == pytest.approx(0.0, abs=1e-6) and away < -0.5
    assert dv_hi < 0  # the criterion with it fails: brake
    np.testing.assert_allclose([dv_lo, dv_hi, dd_lo, dd_hi], reference_bounds(inside), atol=2e-3)
    # just outside the band it is an ordinary lateral obstacle: the bound stops at its band
    outside = _pair(3.8 + side * (half_w + 0.01), gap_s=5.0)
    _, _, dd_lo, dd_hi = np.asarray(_bounds(outside))
    assert (dd_hi if side > 0 else -dd_lo) == pytest.approx(0.01, abs=1e-5)
    # far enough ahead the criterion holds and nothing bounds the lateral move
    far = _pair(3.8 + side * (half_w - 0.01), gap_s=80.0)
    _, _, dd_lo, dd_hi = np.asarray(_bounds(far))
    assert (dd_hi if side > 0 else -dd_lo) > 1.0


def _intrusion_case():
    """The recorded state (quick budget's road and traffic) and a jitted rollout of it."""
    from optdrive.experiments.config import budget_sweep
    from optdrive.sim.env import Env
    from optdrive.sim.state import SimState

    cfg = budget_sweep("quick").train
    params = EnvParams(density_min=cfg.density_min, density_max=cfg.density_max)
    env = Env(cfg.sim_config(), params)
    with np.load(Path(__file__).parent / "data" / "intrusion_state.npz") as f:
        state = env.with_bounds(SimState(**{k: jnp.asarray(f[k]) for k in f.files}), params)

    @jax.jit
    def collides(actions, key):
        def body(st, xs):
            a, k = xs
            _, st, _, term, _, _ = env.step_env(k, st, a, params)
            return st, term

        keys = jax.random.split(key, actions.shape[0])
        return jnp.any(jax.lax.scan(body, state, (actions, keys))[1])

    return collides


_INTRUSION = _intrusion_case()


@settings(max_examples=25, deadline=None)
@given(seed=st.integers(0, 2**31 - 1))
def test_no_collision_after_a_tracking_error_at_a_curve_entry(seed):
    """Regression (found in training, continuous setup): the ego overtaking a slower car on
    its right, 2 cm outside that car's band, enters a curve within a step; the controller's
    tracking error took it past its lateral bound and, with the band's vehicle no longer a
    lateral obstacle, the learner's next steer to the right hit it. Any actions now: safe."""
    actions = jax.random.uniform(jax.random.PRNGKey(seed), (30, 2), minval=-1.0, maxval=1.0)
    assert not bool(_INTRUSION(actions, jax.random.PRNGKey(seed + 1)))


def _merge_case(name):
    """A recorded state 45 steps before an ego collision and the 60 actions that followed.

    Recorded on the old code (issue 16): a uniformly random continuous master on the
    circuit at 30 vehicles / km / lane of IDM / MOBIL traffic (131 vehicles), 64 envs from
    split(PRNGKey(12345), 64); envs 7 and 20 collided at steps 4255 and 4599."""
    from optdrive.sim.env import Env
    from optdrive.sim.state import SimState

    env = Env(SimConfig(road="circuit", n_vehicles=131))
    with np.load(Path(__file__).parent / "data" / "merge_beside_ego.npz") as f:
        arrays = {k.split("/")[1]: jnp.asarray(f[k]) for k in f.files if k.startswith(name)}
    actions = arrays.pop("actions")
    state = env.with_bounds(SimState(**arrays), env.default_params)
    return env, state, actions


@pytest.mark.parametrize("name", ["env7", "env20"])
def test_no_collision_when_a_slow_car_merges_beside_the_ego(name):
    """Regression (issue 16): the ego at 16-19 m/s in the middle lane, a car at 5-7 m/s in
    the right lane steering into it 11 m ahead or alongside. The merging car used to go on
    (it aborted only once alongside) and the ego's bounds ignored it until the boxes
    overlapped, its speed bound still +8 m/s 5.5 m behind it. Now the car turns back while
    the braking criterion with the ego fails, and the ego brakes for it as a leader."""
    env, state, actions = _merge_case(name)
    params = env.default_params

    @jax.jit
    def rollout(state):
        def body(st, a):
            _, st, _, term, _, info = env.step_env(jax.random.PRNGKey(0), st, a, params)
            return st, (term, info["other_collisions"], st.bounds[1])

        return jax.lax.scan(body, state, actions)[1]

    term, other, _ = (np.asarray(x) for x in rollout(state))
    assert not term.any(), f"ego collision at step {int(np.argmax(term))} of the replay"
    assert other.sum() == 0


def test_a_car_steering_into_the_ego_lane_bounds_its_speed_before_overlapping():
    """A slow car 20 m ahead in the next lane, its boxes clear of the ego's band: keeping
    its lane it does not bound the ego's speed; signalling the ego's lane (target lane), or
    drifting towards it (heading: 2.4 m in the 4 s the ego needs to stop), it counts as a
    leader at once."""
    base = _pair(3.8 + 3.6, gap_s=25.0, v_ego=20.0, v_other=6.0)  # ego lane 1, it lane 2
    base = base.replace(target_lane=jnp.asarray([1, 2], jnp.int32))
    free = np.asarray(_bounds(base))
    assert free[1] > 5.0
    signal = base.replace(target_lane=jnp.asarray([1, 1], jnp.int32))
    drift = base.replace(gamma=jnp.asarray([0.0, -0.1], jnp.float32))
    for state in (signal, drift):
        got = np.asarray(_bounds(state))
        assert got[1] < -5.0  # 20 m/s behind a 6 m/s leader 20 m ahead: brake
        np.testing.assert_allclose(got, reference_bounds(state), atol=2e-3)
    # moving away from the ego it does not count
    away = base.replace(gamma=jnp.asarray([0.0, 0.1], jnp.float32))
    assert np.asarray(_bounds(away))[1] > 5.0


def _dense_rollout():
    """jit(key, mix index, density) -> any ego collision / other collisions of a uniformly
    random continuous master on 360 steps of dense traffic (arrays for 30 / km / lane)."""
    from optdrive.sim.config import TRAFFIC_MIXES, max_vehicles_for_density, traffic_mix
    from optdrive.sim.env import Env

    n = max_vehicles_for_density(SimConfig(road="circuit"), 30.0)
    env = Env(SimConfig(road="circuit", n_vehicles=n), EnvParams(density_max=30.0))
    mixes = [traffic_mix(env.default_params, m) for m in TRAFFIC_MIXES]
    table = jax.tree_util.tree_map(lambda *xs: jnp.asarray(xs), *mixes)

    @jax.jit
    def run(key, mix, density):
        params = jax.tree_util.tree_map(lambda x: x[mix], table)
        params = params.replace(density_min=density, density_max=density)
        k0, k1 = jax.random.split(key)
        _, state = env.reset(k0, params)

        def body(st, k):
            ka, ks = jax.random.split(k)
            a = jax.random.uniform(ka, (2,), minval=-1.0, maxval=1.0)
            _, st, _, term, _, info = env.step_env(ks, st, a, params)
            return st, (term, info["other_collisions"])

        term, other = jax.lax.scan(body, state, jax.random.split(k1, 360))[1]
        return jnp.any(term), jnp.sum(other)

    return run, len(mixes)


_DENSE, _N_MIXES = _dense_rollout()


@settings(max_examples=10, deadline=None)
@given(
    seed=st.integers(0, 2**31 - 1),
    mix=st.integers(0, _N_MIXES - 1),
    density=st.floats(15.0, 30.0),
)
def test_no_collision_in_dense_traffic_of_any_mix(seed, mix, density):
    """Property (issue 16): in dense traffic of every named mix, a random ego with the
    safety layer never collides, and neither do the other vehicles."""
    hit, other = _DENSE(jax.random.PRNGKey(seed), mix, density)
    assert not bool(hit) and int(other) == 0
