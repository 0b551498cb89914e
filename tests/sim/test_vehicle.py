"""Analytic checks of the road-frame kinematic bicycle model and the controllers."""

import jax
import jax.numpy as jnp
import numpy as np

from optdrive.sim import EnvParams, SimConfig
from optdrive.sim.road import make_road
from optdrive.sim.vehicle import (
    lateral_control,
    longitudinal_control,
    rk4_step,
    slip_angle,
)

P = EnvParams()
STRAIGHT = make_road(SimConfig(road="straight"))
CIRCUIT = make_road(SimConfig(road="circuit"))
DT = 0.1


def _integrate(road, x, a, delta, length, steps, dt=DT):
    def body(x, _):
        x = rk4_step(road, *x, a, delta, length, P.lr_frac, dt)
        return x, x

    _, traj = jax.lax.scan(body, x, None, length=steps)
    return [np.asarray(t) for t in traj]


def test_straight_drive_travels_v_times_t():
    v0 = 27.0
    x = (jnp.array(10.0), jnp.array(5.4), jnp.array(0.0), jnp.array(v0))
    s, d, g, v = _integrate(STRAIGHT, x, 0.0, 0.0, 4.5, steps=300)
    travelled = np.unwrap(s, period=STRAIGHT.length)[-1] - 10.0
    assert abs(travelled - v0 * 30.0) < 1e-2 * v0
    np.testing.assert_allclose(d, 5.4, atol=1e-4)
    np.testing.assert_allclose(v, v0, atol=1e-4)


def test_constant_steering_follows_bicycle_circle():
    """On a straight road frame the global frame is (s, d'); radius R = l_r / sin(beta)."""
    length, delta, v0 = 4.5, 0.05, 10.0
    x = (jnp.array(500.0), jnp.array(5.4), jnp.array(0.0), jnp.array(v0))
    s, d, _, _ = _integrate(STRAIGHT, x, 0.0, delta, length, steps=400)
    px, py = s.astype(np.float64), d.astype(np.float64)
    # algebraic circle fit: x^2 + y^2 + D x + E y + F = 0
    A = np.stack([px, py, np.ones_like(px)], axis=1)
    sol, *_ = np.linalg.lstsq(A, -(px**2 + py**2), rcond=None)
    cx, cy = -sol[0] / 2, -sol[1] / 2
    radius = np.sqrt(cx**2 + cy**2 - sol[2])
    beta = float(slip_angle(delta, P.lr_frac))
    expected = P.lr_frac * length / np.sin(beta)
    assert abs(radius - expected) / expected < 0.01


def test_lane_keeping_on_curve_holds_offset():
    """delta_nom keeps a vehicle on its lane through a half circle (road-frame exactness)."""
    length = 4.5
    s, d, g, v = jnp.array(200.0), jnp.array(9.0), jnp.array(0.0), jnp.array(30.0)
    ds = []
    for _ in range(150):
        delta = lateral_control(0.0, CIRCUIT, s, d, g, v, length, P, DT)
        s, d, g, v = rk4_step(CIRCUIT, s, d, g, v, 0.0, delta, length, P.lr_frac, DT)
        ds.append(float(d))
    assert np.max(np.abs(np.array(ds) - 9.0)) < 0.05


def _track(v_target=None, d_target=None, v0=20.0, d0=1.8, steps=150):
    s, d, g, v = jnp.array(0.0), jnp.array(d0), jnp.array(0.0), jnp.array(v0)
    vs, dd = [], []
    for _ in range(steps):
        a = longitudinal_control((v_target if v_target is not None else v) - v, v, P, DT)
        ref = d_target if d_target is not None else d
        delta = lateral_control(ref - d, STRAIGHT, s, d, g, v, 4.5, P, DT)
        s, d, g, v = rk4_step(STRAIGHT, s, d, g, v, a, delta, 4.5, P.lr_frac, DT)
        vs.append(float(v))
        dd.append(float(d))
    return np.array(vs), np.array(dd)


def test_longitudinal_step_response_settles_without_oscillation():
    for v0, vt in [(20.0, 25.0), (28.0, 22.0)]:
        vs, _ = _track(v_target=vt, v0=v0, steps=60)
        err = (vt - vs) * np.sign(vt - v0)
        assert np.all(err >= -1e-4), "overshoot"
        assert np.all(np.diff(err) <= 1e-5), "not monotone"
        assert abs(vs[-1] - vt) < 0.02
        accel = np.abs(np.diff(np.concatenate([[v0], vs]))) / DT
        assert accel.max() <= P.accel_max + 1e-3


def test_lateral_step_response_settles_without_oscillation():
    for v0 in (10.0, 30.0):
        _, dd = _track(d_target=5.4, v0=v0, d0=1.8, steps=200)
        assert dd.max() <= 5.4 + 0.02, f"overshoot at {v0} m/s: {dd.max() - 5.4:.3f} m"
        assert np.all(np.diff(dd) >= -1e-4), "not monotone"
        assert abs(dd[-1] - 5.4) < 0.02


def test_track_is_the_controllers_then_rk4_in_substeps():
    """`track` (one MDP step) = lateral/longitudinal control then RK4, per substep."""
    from optdrive.sim.vehicle import track

    kin = (jnp.array(30.0), jnp.array(3.0), jnp.array(0.05), jnp.array(25.0))
    v_ref, d_ref, length = jnp.array(27.0), jnp.array(5.4), jnp.array(4.5)
    for substeps in (1, 3):
        h = DT / substeps
        want = kin
        for _ in range(substeps):
            s, d, g, v = want
            a = longitudinal_control(v_ref - v, v, P, h)
            delta = lateral_control(d_ref - d, CIRCUIT, s, d, g, v, length, P, h)
            want = rk4_step(CIRCUIT, s, d, g, v, a, delta, length, P.lr_frac, h)
        got = track(CIRCUIT, P, kin, v_ref, d_ref, length, DT, substeps)
        np.testing.assert_allclose(np.asarray(got), np.asarray(want), rtol=1e-6)


def test_a_lorry_changing_right_on_an_arc_keeps_its_box_on_the_road():
    """A 12 m x 2.5 m vehicle changing into the rightmost lane, straight and on the
    circuit's arcs, at 15-40 m/s: its turned box never crosses the road's right edge and it
    overshoots the lane centre no more than a car (0.03 m; at the car's gain: up to 0.8 m)."""
    from optdrive.sim.collisions import box_half_extents
    from optdrive.sim.vehicle import track

    cfg = SimConfig(road="circuit")
    centre = 0.5 * cfg.lane_width

    @jax.jit
    def change(v0, s0):
        def step(kin, _):
            kin = track(CIRCUIT, P, kin, v0, centre, 12.0, cfg.dt, cfg.substeps)
            _, lat = box_half_extents(12.0, 2.5, kin[2])
            return kin, (kin[1] - lat, kin[1])

        kin = (s0, jnp.float32(3 * centre), jnp.float32(0.0), v0)
        return jax.lax.scan(step, kin, None, length=200)[1]

    for v0 in (15.0, 25.0, 35.0, 40.0):
        for s0 in (0.0, 300.0, 500.0):  # straight, on an arc, leaving it
            edge, d = change(jnp.float32(v0), jnp.float32(s0))
            assert float(edge.min()) > 0.2, (v0, s0, float(edge.min()))
            assert float(d.min()) > centre - 0.05, (v0, s0, float(d.min()))  # a car: 0.03
            assert abs(float(d[-1]) - centre) < 0.05


def test_the_length_scaled_gain_and_limit_leave_cars_unchanged():
    """Up to 5 m the steering is exactly clip(delta_nom + k_d dd, +-steer_max); longer, the
    gain falls as 1 / L and the limit's tangent grows as L."""
    from optdrive.sim.vehicle import nominal_steer, steer_limit

    s, d, g, v = jnp.array(100.0), jnp.array(3.0), jnp.array(0.01), jnp.array(25.0)
    for length, k in ((4.0, P.k_d), (5.0, P.k_d), (10.0, P.k_d / 2)):
        for dd in (0.2, 5.0):  # inside the limit, and saturated
            nom = nominal_steer(CIRCUIT, s, d, g, v, length, P, DT)
            got = lateral_control(dd, CIRCUIT, s, d, g, v, length, P, DT)
            lim = P.steer_max if length <= 5.0 else np.arctan(np.tan(P.steer_max) * 2.0)
            want = jnp.clip(nom + k * dd, -lim, lim)
            if length <= 5.0:
                assert float(got) == float(want)
                assert float(steer_limit(P, length)) == np.float32(P.steer_max)
            else:
                np.testing.assert_allclose(float(got), float(want), rtol=1e-6)


def test_a_lorry_holds_its_lane_through_the_tightest_arcs():
    """hwsim's R = 100 m arcs: at steer_max a vehicle longer than 10 m cannot follow them
    and drifts off the road on the outside; at its own limit a 12 m lorry keeps its lane."""
    from optdrive.sim.collisions import box_half_extents
    from optdrive.sim.vehicle import track

    cfg = SimConfig(road="hwsim")
    road = make_road(cfg)

    def lap(v0, d0):
        def step(kin, _):
            kin = track(road, P, kin, v0, d0, 12.0, cfg.dt, cfg.substeps)
            _, lat = box_half_extents(12.0, 2.5, kin[2])
            return kin, (kin[1] - lat, kin[1] + lat, kin[1])

        kin = (jnp.float32(0.0), d0, jnp.float32(0.0), v0)
        steps = int(road.length / float(v0) / cfg.dt)  # one lap
        return jax.jit(lambda k: jax.lax.scan(step, k, None, length=steps)[1])(kin)

    for v0 in (15.0, 30.0, 40.0):
        for lane in range(cfg.n_lanes):
            centre = (lane + 0.5) * cfg.lane_width
            lo, hi, d = lap(jnp.float32(v0), jnp.float32(centre))
            assert float(lo.min()) > 0.0 and float(hi.max()) < road.width, (v0, lane)
            assert float(jnp.abs(d - centre).max()) < 0.3, (v0, lane)
