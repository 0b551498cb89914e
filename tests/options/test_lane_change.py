"""The lane-change option's lateral reference, applied every step through the real
`lateral_control` + `rk4_step` (dt = 0.1 s, one sub-step).

Lateral acceleration is the second difference of d over the steps (see lane_change.py).
"""

import functools

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from optdrive.options.lane_change import lane_change_reference, lateral_speed_gain
from optdrive.sim import EnvParams, SimConfig
from optdrive.sim.road import make_road
from optdrive.sim.vehicle import lateral_control, rk4_step

P = EnvParams()
DT = 0.1
TOL = 0.05  # the option's termination tolerance (m)
A_MAX = 1.5  # comfort limit on the lateral acceleration (m/s^2)
WARM = 15  # lane-keeping steps before the option starts (gamma settles to -kappa l_r in a curve)
STEPS = 135  # option steps; at 30 m/s a run from s = 255 m stays in the first curve (< 721 m)
ROADS = {name: make_road(SimConfig(road=name)) for name in ("straight", "circuit")}
LW = ROADS["circuit"].lane_width  # SimConfig's 3.6 m, whatever the preset
IN_CURVE = 255.0  # the circuit's first R = 150 m half circle spans s in [250, 721.2) m


@functools.partial(jax.jit, static_argnums=0)
def _simulate(road, s0, d0, d_t, v0, length):
    """d (B, WARM + STEPS + 1) of B vehicles: lane keeping (dd = 0), then the option."""

    def one(s0, d0, d_t, v0, length):
        def body(x, k):
            s, d, g, v = x
            dd = lane_change_reference(d_t - d, v, g, length, P, DT, lane_width=road.lane_width)
            dd = jnp.where(k < WARM, 0.0, dd)
            delta = lateral_control(dd, road, s, d, g, v, length, P, DT)
            x = rk4_step(road, s, d, g, v, 0.0, delta, length, P.lr_frac, DT)
            return x, x[1]

        _, d = jax.lax.scan(body, (s0, d0, jnp.zeros_like(s0), v0), jnp.arange(WARM + STEPS))
        return jnp.concatenate([d0[None], d])

    return jax.vmap(one)(s0, d0, d_t, v0, length)


def _case(road, d0, d_t, v=30.0, length=4.5, s0=None):
    if s0 is None:
        s0 = 100.0 if road == "straight" else IN_CURVE
    return (road, s0, d0, d_t, v, length)


LEFT, RIGHT = (5.4, 9.0), (5.4, 1.8)  # middle lane centre -> left / right lane centre
CASES = {
    **{
        f"{road}-{name}-{v:g}-{length:g}": _case(road, *lr, v, length)
        for road in ("straight", "circuit")
        for name, lr in (("left", LEFT), ("right", RIGHT))
        for v in (30.0, 15.0)
        for length in (4.0, 4.5, 5.0)
    },
    "straight-left-10-4.5": _case("straight", *LEFT, 10.0),
    # off-centre starts (e = d_T - d = +-2.0 and +-0.3 m)
    **{
        f"{road}-off{e:+g}-{v:g}": _case(road, d_t - e, d_t, v)
        for road in ("straight", "circuit")
        for e, d_t in ((2.0, 9.0), (-2.0, 1.8), (0.3, 5.4), (-0.3, 5.4))
        for v in (30.0, 15.0)
    },
    # starts within the termination tolerance of the old lane's centre (the dead zone)
    **{
        f"{road}-dead{e:+g}": _case(road, d_t - e, d_t)
        for road in ("straight", "circuit")
        for e, d_t in ((3.55, 9.0), (3.65, 9.0), (-3.55, 1.8), (-3.65, 1.8))
    },
    # lane changes across the circuit's curve exit (s = 721 m) and entry (s = 971 m), and
    # plain lane keeping (e = 0 gives dd = 0) over the same stretch as the baseline
    **{
        f"boundary-{name}-{s0:g}": _case("circuit", *lr, s0=s0)
        for name, lr in (("left", LEFT), ("right", RIGHT), ("keep", (5.4, 5.4)))
        for s0 in (620.0, 860.0)
    },
}


@functools.cache
def _runs(road):
    names = [n for n, c in CASES.items() if c[0] == road]
    cols = [jnp.array([CASES[n][i] for n in names], jnp.float32) for i in range(1, 6)]
    d = np.asarray(_simulate(ROADS[road], *cols), np.float64)
    return dict(zip(names, d, strict=True))


def metrics(name):
    """What the requirements are about, for the option part of run `name`."""
    road, _, _, d_t, _, _ = CASES[name]
    full = _runs(road)[name]
    d = full[WARM:]  # d[0]: at the option's start
    e = d_t - d
    sgn = np.sign(e[0]) if e[0] != 0 else 1.0
    reached = np.abs(e) < TOL
    k_end = int(np.argmax(reached)) if reached.any() else None
    accel = np.diff(full[WARM - 1 :], 2) / DT**2  # from the step before the start
    return {
        "duration": k_end * DT if k_end is not None else np.inf,
        "worst_step": float(np.min(np.diff(d) * sgn)),  # < 0: moved away from the target
        "overshoot": float(max(0.0, np.max(-e * sgn))),
        "peak_accel": float(np.max(np.abs(accel))),
        "settled": k_end is not None and bool(reached[k_end:].all()),
        "final": float(abs(e[-1])),
    }


def _check_clean(m, name):
    assert m["worst_step"] >= -1e-5, f"{name}: moved away from the target by {-m['worst_step']}"
    assert m["overshoot"] <= 1e-4, f"{name}: overshoot {m['overshoot']:.4f} m"
    assert m["settled"], f"{name}: left the tolerance after reaching it"
    assert m["final"] < 1e-3, f"{name}: final error {m['final']:.4f} m"


FULL = [n for n in CASES if n.split("-")[1] in ("left", "right") and n[0] in "sc"]
FULL_30 = [n for n in FULL if n.split("-")[2] == "30"]
FULL_15 = [n for n in FULL if n.split("-")[2] == "15"]


@pytest.mark.parametrize("name", FULL_30)
def test_full_lane_change_at_30_takes_5s_monotone_and_comfortable(name):
    m = metrics(name)
    assert 4.5 <= m["duration"] <= 5.5, f"{name}: {m['duration']:.1f} s"
    assert m["peak_accel"] <= A_MAX, f"{name}: {m['peak_accel']:.2f} m/s^2"
    _check_clean(m, name)


@pytest.mark.parametrize("name", FULL_15)
def test_full_lane_change_at_15_completes_monotone(name):
    """Duration law: 5 s down to V_KNEE = 15 m/s, 5 s * 15 / v below."""
    m = metrics(name)
    assert 4.5 <= m["duration"] <= 5.5, f"{name}: {m['duration']:.1f} s"
    assert m["peak_accel"] <= A_MAX, f"{name}: {m['peak_accel']:.2f} m/s^2"
    _check_clean(m, name)


def test_below_the_knee_the_duration_grows_as_one_over_v():
    m = metrics("straight-left-10-4.5")
    assert abs(m["duration"] - 5.0 * 15.0 / 10.0) <= 0.5, m["duration"]
    # the ramps scale with v^2, the first step's kick (the peak here) with v
    assert m["peak_accel"] <= A_MAX * 10.0 / 15.0, m["peak_accel"]
    _check_clean(m, "straight-left-10-4.5")


@pytest.mark.parametrize("name", [n for n in CASES if "-off" in n])
def test_off_centre_start_converges_monotonically_without_overshoot(name):
    m = metrics(name)
    assert m["duration"] <= 5.0, f"{name}: {m['duration']:.1f} s"
    _check_clean(m, name)


@pytest.mark.parametrize("name", [n for n in CASES if "-dead" in n])
def test_start_within_tolerance_of_the_lane_centre_ramps_smoothly(name):
    m = metrics(name)
    assert 4.3 <= m["duration"] <= 5.7, f"{name}: {m['duration']:.1f} s"
    assert m["peak_accel"] <= A_MAX, f"{name}: {m['peak_accel']:.2f} m/s^2"
    _check_clean(m, name)


@pytest.mark.parametrize("s0", [620.0, 860.0])
@pytest.mark.parametrize("side", ["left", "right"])
def test_lane_change_across_curve_boundary(side, s0):
    """A step straddling a curvature change moves d by ~0.02 m even in lane keeping
    (delta_nom uses the curvature at the step's start); the lane change adds nothing to it."""
    keep = _runs("circuit")[f"boundary-keep-{s0:g}"]
    jump = np.max(np.abs(np.diff(keep)))  # d does not move in lane keeping but at the jump
    assert 0.005 < jump < 0.04
    m = metrics(f"boundary-{side}-{s0:g}")
    assert 4.5 <= m["duration"] <= 5.5, m["duration"]
    assert m["worst_step"] >= -jump - 1e-3
    assert m["overshoot"] <= TOL
    assert m["settled"] and m["final"] < 1e-3


def test_gain_is_the_one_step_lateral_speed_per_metre():
    road = ROADS["straight"]
    for v in (15.0, 30.0):
        for length in (4.0, 5.0):
            s, d, g = jnp.array(100.0), jnp.array(5.4), jnp.array(0.0)
            delta = lateral_control(0.3, road, s, d, g, jnp.array(v), length, P, DT)
            _, d1, _, _ = rk4_step(road, s, d, g, jnp.array(v), 0.0, delta, length, P.lr_frac, DT)
            measured = float(d1 - d) / DT / 0.3
            assert measured == pytest.approx(float(lateral_speed_gain(v, length, P, DT)), rel=3e-3)


def test_pure_vectorised_and_zero_at_the_target():
    e = jnp.array([3.6, -3.6, 2.0, -0.3, 0.01, 0.0])
    v = jnp.array([30.0, 30.0, 15.0, 20.0, 30.0, 30.0])
    gamma = jnp.array([0.0, 0.02, -0.01, 0.0, 0.0, 0.0])
    length = jnp.array([4.0, 5.0, 4.5, 4.5, 4.0, 5.0])
    ref = functools.partial(lane_change_reference, dt=DT, lane_width=LW)
    batched = jax.jit(lambda *a: ref(*a, P))(e, v, gamma, length)
    single = [float(ref(*a, P)) for a in zip(e, v, gamma, length, strict=True)]
    np.testing.assert_allclose(batched, single, rtol=1e-6)
    assert batched.shape == (6,)
    assert np.all(np.sign(batched) == np.sign(e))
    assert float(batched[-1]) == 0.0
    # vmapped over EnvParams too (e.g. a batch of environments with their own gains)
    params = jax.tree_util.tree_map(lambda x: jnp.full((6,), x), P)
    out = jax.vmap(lambda *a: ref(*a[:4], a[4]))(e, v, gamma, length, params)
    np.testing.assert_allclose(out, batched, rtol=1e-6)
