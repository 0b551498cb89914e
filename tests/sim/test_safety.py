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
    # boxes grow with the heading error: half extents along and across the road
    c, s = np.abs(np.cos(x.gamma)), np.abs(np.sin(x.gamma))
    lon, lat = (x.length * c + x.width * s) / 2, (x.length * s + x.width * c) / 2
    v_hi = np.sqrt(2 * b * (DMAX - le / 2 - xs))
    v_lo, d_lo, d_hi = 0.0, we / 2 + P.margin_d, ROAD.width - we / 2 - P.margin_d
    for j in range(1, len(x.s)):
        if not x.valid[j]:
            continue
        ds = (x.s[j] - se) % L
        ds = (ds - L if ds > L / 2 else ds) * gap_scale(ROAD)
        if abs(ds) > DMAX:
            continue
        gap = abs(ds) - (lon[0] + lon[j])
        half_w = we / 2 + lat[j] + P.margin_d  # where the ego's centre may go
        ahead = ds >= 0
        vf, vl = (ve, x.v[j]) if ahead else (x.v[j], ve)
        fails = min(gap, gap + (vl**2 - vf**2) / (2 * b)) < xs
        overlap = abs(x.d[j] - de) < half_w + lat[0] - we / 2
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
    params = EnvParams(density_min=cfg.env.density_min, density_max=cfg.env.density_max)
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

    env = Env(SimConfig(road="circuit", n_vehicles=131))
    return (env, *_recorded(env, env.default_params, "merge_beside_ego.npz", name))


def _recorded(env, params, file, name):
    """(state with its bounds, actions (T, 2)) recorded as `name/<field>` in data/`file`."""
    from optdrive.sim.state import SimState

    with np.load(Path(__file__).parent / "data" / file) as f:
        arrays = {k.split("/")[1]: jnp.asarray(f[k]) for k in f.files if k.startswith(name + "/")}
    actions = arrays.pop("actions")
    return env.with_bounds(SimState(**arrays), params), actions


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


@pytest.mark.slow  # a long rollout of its own scenario
def test_no_collision_when_the_ego_sweeps_across_the_road():
    """Regression (the paper run, continuous seed 9, the evaluation after episode 170): the
    ego at 36 m/s in the left lane steered as far right as the bounds allowed, crossing all
    three lanes in 0.9 s at up to 0.43 rad of heading error. It reached its bound d = 0.98 m
    still turned 0.07 rad, and its box, widened by the heading, crossed the road edge: the
    bounds held only where its centre could go. The 15 recorded actions, then the last one
    held for 3 s more: the box now stays on the road, because the bounds narrowed."""
    from optdrive.sim.collisions import half_extents
    from optdrive.sim.env import Env

    params = EnvParams(rule_slow_lo=-10.0, rule_slow_hi=-5.0)  # the run's traffic (varied)
    env = Env(SimConfig(road="circuit", n_vehicles=50), params)
    state, actions = _recorded(env, params, "off_road_sweep.npz", "seed9")
    actions = jnp.concatenate([actions, jnp.tile(actions[-1:], (30, 1))])

    @jax.jit
    def replay(state):
        def body(st, a):
            _, st, _, term, _, _ = env.step_env(jax.random.PRNGKey(0), st, a, params)
            _, lat = half_extents(st)
            static = ego_bounds(env.road, params, st, env.config.d_max)  # the centre's
            narrowed = st.bounds[2] - static[2]  # by the lateral motion bound (m)
            return st, (term, st.d[0] - lat[0], st.d[0] + lat[0], narrowed)

        return jax.lax.scan(body, state, actions)[1]

    term, low, high, narrowed = (np.asarray(x) for x in replay(state))
    assert not term.any(), f"ego collision at step {int(np.argmax(term))} of the replay"
    assert low.min() >= params.margin_d - 0.01 and high.max() <= ROAD.width
    assert narrowed.max() > 0.3  # the right bound narrowed on the way: that did the work


def _turned_ego(d, gamma, s=300.0, v=36.0):
    """The ego alone at offset d (m), turned gamma (rad); s = 300 m: in the circuit's first
    curve (radius 150 m, to the left), 5 m: on its first straight."""
    state = _pair(d, gap_s=0.0, v_ego=v).replace(valid=jnp.asarray([True, False]))
    return state.replace(
        s=jnp.asarray([s, s]), d=jnp.asarray([d, d]), gamma=jnp.asarray([gamma, 0.0])
    )


def test_lateral_bound_keeps_the_box_inside_until_the_ego_has_straightened():
    """The ego in the left lane of a left-hand curve at 36 m/s, turned 0.4 rad to the right
    (14 m/s sideways): its right bound narrows to the references after which, keeping its
    offset, it straightens with its box inside the margin, and the bound is tight: 10 cm
    further and the box crosses the margin. Straight, or on the straight (where the
    curve does not turn the lane away under it), the ego keeps the whole interval."""
    from optdrive.sim.safety import box_reach

    d = 9.0
    state = _turned_ego(d, -0.4)
    static = np.asarray(_bounds(state))
    moving = np.asarray(jnp.stack(ego_bounds(ROAD, P, state, DMAX, motion=(0.1, 1))))
    np.testing.assert_array_equal(moving[[0, 1, 3]], static[[0, 1, 3]])
    assert moving[2] - static[2] > 1.0
    e_lo = d + static[2] - 0.5 * float(state.width[0])
    assert e_lo == pytest.approx(P.margin_d, abs=1e-4)  # the box may go to the margin

    def low_edge(dd):
        return float(box_reach(ROAD, P, state, jnp.float32(dd), 0.1, 1)[0])

    assert low_edge(moving[2]) >= e_lo - 1e-4
    assert low_edge(moving[2] - 0.1) < e_lo
    for other in (_turned_ego(d, 0.0), _turned_ego(d, -0.4, s=5.0)):
        got = jnp.stack(ego_bounds(ROAD, P, other, DMAX, motion=(0.1, 1)))
        np.testing.assert_allclose(np.asarray(got), np.asarray(_bounds(other)), atol=1e-6)


def _fixed_search_bounds(state, dd_lo, dd_hi, dt, substeps):
    """Reference: `lateral_motion_bounds` with its bisection run SEARCH_ITERS times always
    (as up to 2026-12-23), whether or not a bracket has a sign change."""
    from optdrive.sim.safety import SEARCH_ITERS, box_reach, nominal_steer

    de, we = state.d[0], state.width[0]
    e_lo, e_hi = de + dd_lo - 0.5 * we, de + dd_hi + 0.5 * we
    nom = nominal_steer(ROAD, state.s[0], de, state.gamma[0], state.v[0], state.length[0], P, dt)
    a = jnp.clip((-P.steer_max - nom) / P.k_d, dd_lo, dd_hi) if substeps == 1 else dd_lo
    b = jnp.clip((P.steer_max - nom) / P.k_d, dd_lo, dd_hi) if substeps == 1 else dd_hi
    lo_a, hi_a = box_reach(ROAD, P, state, a, dt, substeps)
    lo_b, hi_b = box_reach(ROAD, P, state, b, dt, substeps)
    ha, hb, la, lb = a, b, a, b
    for _ in range(SEARCH_ITERS):
        xh, xl = 0.5 * (ha + hb), 0.5 * (la + lb)
        right_h = box_reach(ROAD, P, state, xh, dt, substeps)[1] - e_hi < 0.0
        right_l = box_reach(ROAD, P, state, xl, dt, substeps)[0] - e_lo < 0.0
        ha, hb = jnp.where(right_h, xh, ha), jnp.where(right_h, hb, xh)
        la, lb = jnp.where(right_l, xl, la), jnp.where(right_l, lb, xl)
    hi = jnp.where(hi_b <= e_hi, dd_hi, jnp.where(hi_a > e_hi, dd_lo, ha))
    lo = jnp.where(lo_a >= e_lo, dd_lo, jnp.where(lo_b < e_lo, dd_hi, lb))
    mid, bad = 0.5 * (lo + hi), lo > hi
    searched = ~(hi_b <= e_hi) & ~(hi_a > e_hi) | ~(lo_a >= e_lo) & ~(lo_b < e_lo)
    return jnp.where(bad, mid, lo), jnp.where(bad, mid, hi), searched


@pytest.mark.parametrize("substeps", [1, 2])
def test_the_lateral_search_stops_early_only_where_no_env_of_the_batch_needs_it(substeps):
    """The bisection is a while loop that ends at once where neither bracket has a sign
    change (nearly every step). Under vmap, a batch mixing egos whose search decides a bound
    (turned towards the road edge in the curve) with egos whose bounds are decided at the
    ends gives every ego the bounds of the fixed 5-step search, bit for bit; and a batch
    where none needs it as well."""
    from optdrive.sim.safety import lateral_motion_bounds

    gammas = jnp.linspace(-0.45, 0.45, 19)
    states = jax.vmap(lambda g: _turned_ego(9.0, g))(gammas)
    dd = jax.vmap(lambda st: jnp.stack(ego_bounds(ROAD, P, st, DMAX)))(states)
    args = (dd[:, 2], dd[:, 3], 0.1, substeps)

    def ours(st, lo, hi):
        return jnp.stack(lateral_motion_bounds(ROAD, P, st, lo, hi, 0.1, substeps))

    def ref(st, lo, hi):
        lo, hi, searched = _fixed_search_bounds(st, lo, hi, 0.1, substeps)
        return jnp.stack([lo, hi]), searched

    got = jax.jit(jax.vmap(ours))(states, *args[:2])
    want, searched = jax.jit(jax.vmap(ref))(states, *args[:2])
    searched = np.asarray(searched)
    assert searched.any() and not searched.all()  # a mixed batch
    np.testing.assert_array_equal(np.asarray(got), np.asarray(want))
    calm = np.flatnonzero(~searched)  # a batch of only those that need no search
    got_calm = jax.jit(jax.vmap(ours))(*(jax.tree.map(lambda x: x[calm], (states, *args[:2]))))
    np.testing.assert_array_equal(np.asarray(got_calm), np.asarray(want)[calm])


def _sweep_run(road, substeps):
    """jit(key, density) -> (ego collisions, min box edge to the road edges) of 8 envs
    driven 300 steps by the sweep driver (full lateral authority, edge to edge)."""
    from optdrive.options.hierarchy import HierarchicalEnv
    from optdrive.rollout import SweepPolicy, rollout
    from optdrive.sim.collisions import half_extents
    from optdrive.sim.config import max_vehicles_for_density
    from optdrive.sim.env import Env

    n = max_vehicles_for_density(SimConfig(road=road), 25.0)
    env = Env(SimConfig(road=road, n_vehicles=n, substeps=substeps))
    he = HierarchicalEnv(env, "continuous")

    @jax.jit
    def run(key, density):
        params = env.default_params.replace(density_min=density, density_max=density)

        def one(k):
            tr = rollout(he, SweepPolicy(), k, 300, params=params, keep_states=True)
            _, lat = jax.vmap(half_extents)(tr.states)
            d = tr.states.d[:, 0]
            return jnp.sum(tr.collision), jnp.min(
                jnp.minimum(d - lat[:, 0], env.road.width - d - lat[:, 0])
            )

        return jax.vmap(one)(jax.random.split(key, 8))

    return run


_SWEEPS = {}


@pytest.mark.slow  # hypothesis: one compile per drawn shape
@settings(max_examples=12, deadline=None)
@given(
    seed=st.integers(0, 2**31 - 1),
    case=st.sampled_from([("hwsim", 1), ("circuit", 2)]),
    density=st.floats(1.0, 25.0),
)
def test_sweeping_ego_never_collides(seed, case, density):
    """Property: the worst-case lateral driver (rollout.SweepPolicy), on either curved road,
    one or two substeps, any density up to 25 / km / lane: no ego collision, and its box
    never closer to a road edge than the margin allows (less the curves' tracking error)."""
    if case not in _SWEEPS:
        _SWEEPS[case] = _sweep_run(*case)
    hits, edge = (np.asarray(x) for x in _SWEEPS[case](jax.random.PRNGKey(seed), density))
    assert hits.sum() == 0
    assert edge.min() > 0.0
