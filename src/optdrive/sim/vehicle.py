"""Kinematic bicycle model in the road frame (RK4) and the two motion controllers.

Road-frame kinematic bicycle model (docs/design.md §4), per vehicle:
    s' = v cos(gamma + beta) / (1 - kappa d'),   d' = d - W/2
    d_dot = v sin(gamma + beta)
    gamma' = v sin(beta) / l_r - kappa s'
    v' = a / cos(beta),   beta = atan(l_r tan(delta) / L)
Exact on curved roads: no projection search is needed.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from optdrive.sim.road import Road


def slip_angle(delta, lr_frac):
    """Slip angle beta (rad) of steering `delta` (rad); tan(beta) = (l_r / L) tan(delta)."""
    return jnp.arctan(lr_frac * jnp.tan(delta))


def _derivatives(road: Road, x, a, beta, lr):
    s, d, gamma, v = x
    kappa = road.curvature(road.wrap(s))
    dprime = d - 0.5 * road.width
    heading = gamma + beta
    s_dot = v * jnp.cos(heading) / (1.0 - kappa * dprime)
    d_dot = v * jnp.sin(heading)
    g_dot = v * jnp.sin(beta) / lr - kappa * s_dot
    v_dot = a / jnp.cos(beta)
    return (s_dot, d_dot, g_dot, v_dot)


def rk4_step(road: Road, s, d, gamma, v, a, delta, length, lr_frac, dt):
    """Advance (s, d, gamma, v) (..., N) by `dt` (s) under held inputs a (m/s^2), delta (rad).

    Returns the new (s, d, gamma, v); s is wrapped into [0, road.length), v kept >= 0.
    """
    lr = lr_frac * length
    beta = slip_angle(delta, lr_frac)
    x0 = (s, d, gamma, v)

    def add(x, k, h):
        return tuple(xi + h * ki for xi, ki in zip(x, k, strict=True))

    k1 = _derivatives(road, x0, a, beta, lr)
    k2 = _derivatives(road, add(x0, k1, 0.5 * dt), a, beta, lr)
    k3 = _derivatives(road, add(x0, k2, 0.5 * dt), a, beta, lr)
    k4 = _derivatives(road, add(x0, k3, dt), a, beta, lr)
    x1 = tuple(
        xi + dt / 6.0 * (p + 2.0 * q + 2.0 * r + w)
        for xi, p, q, r, w in zip(x0, k1, k2, k3, k4, strict=True)
    )
    s1, d1, g1, v1 = x1
    return road.wrap(s1), d1, g1, jnp.maximum(v1, 0.0)


def longitudinal_control(dv, v, params, dt):
    """Acceleration (m/s^2) tracking a speed change `dv` (m/s): a = k_v dv, within limits.

    The lower clip `-v / dt` makes a vehicle stop at v = 0 instead of reversing.
    """
    a = jnp.clip(params.k_v * dv, -params.accel_max, params.accel_max)
    return jnp.maximum(a, -v / dt)


STEER_LENGTH = 5.0
"""Vehicles longer than this (m) steer by their length (`steer_gain`, `steer_limit`)."""


def steer_gain(params, length):
    """Lateral controller gain (rad/m) of a vehicle `length` (...) (m) long: k_d for a car,
    k_d * STEER_LENGTH / length for a longer one.

    A lane change builds up heading at v sin(beta) / l_r, and the steering must take it out
    again within its limit. At the car's gain a 12 m lorry turned more than that: it
    overshot the lane centre by up to 0.8 m (35 m/s, the circuit's arcs), and its turned
    box crossed the road edge. At the scaled gain it settles without overshoot
    (tests/sim/test_vehicle.py). Cars (<= STEER_LENGTH) are unchanged, bit for bit."""
    return jnp.where(length > STEER_LENGTH, params.k_d * STEER_LENGTH / length, params.k_d)


def steer_limit(params, length):
    """Steering limit (rad) of a vehicle `length` (...) (m) long: steer_max for a car; for
    a longer one the angle that gives the same curvature, tan(limit) = tan(steer_max) *
    length / STEER_LENGTH (a kinematic bicycle turns with curvature ~ tan(delta) / length).

    At steer_max a vehicle longer than 10 m could not follow hwsim's R = 100 m arcs at all:
    it drifted off the road on the outside (`optdrive bench safety --traffic lorry`)."""
    long = jnp.arctan(jnp.tan(params.steer_max) * length / STEER_LENGTH)
    return jnp.where(length > STEER_LENGTH, long, params.steer_max)


def lateral_control(dd, road: Road, s, d, gamma, v, length, params, dt):
    """Steering (rad) tracking a lateral offset change `dd` (m): delta = delta_nom + k dd
    within +-limit; k and the limit are the vehicle's (`steer_gain`, `steer_limit`: a
    car's are k_d and steer_max).

    delta_nom aligns the velocity with the lane over the coming step of length `dt`: with
    beta held, the heading drifts at v (beta / l_r - kappa_eff), so the step-averaged
    heading error is gamma + dt/2 v (beta / l_r - kappa_eff); setting it to -beta gives
    beta_nom = (-gamma + dt/2 v kappa_eff) / (1 + dt/2 v / l_r). Aligning at the step start
    instead would overshoot the heading whenever dt v / l_r > 1 (e.g. 30 m/s, 0.1 s).
    """
    delta_nom = nominal_steer(road, s, d, gamma, v, length, params, dt)
    car = jnp.clip(delta_nom + params.k_d * dd, -params.steer_max, params.steer_max)
    limit = steer_limit(params, length)
    long = jnp.clip(delta_nom + steer_gain(params, length) * dd, -limit, limit)
    # a car's steering as one expression of its own: selected per vehicle, so XLA compiles
    # a car's arithmetic as before (one shared expression rounded others' offsets by 1 ulp)
    return jnp.where(length > STEER_LENGTH, long, car)


def nominal_steer(road: Road, s, d, gamma, v, length, params, dt):
    """delta_nom (rad) of `lateral_control`, before the input limit."""
    lr = params.lr_frac * length
    kappa = road.curvature(s)
    kappa_eff = kappa / (1.0 - kappa * (d - 0.5 * road.width))
    half = 0.5 * dt * v
    beta_nom = (-gamma + half * kappa_eff) / (1.0 + half / lr)
    beta_nom = jnp.clip(beta_nom, -0.5, 0.5)
    return jnp.arctan(jnp.tan(beta_nom) / params.lr_frac)


def track(road: Road, params, kin, v_ref, d_ref, length, dt, substeps: int):
    """One MDP step of `dt` (s): the controllers track the held references v_ref (m/s) and
    d_ref (m) over `substeps` (static) RK4 steps. kin = (s, d, gamma, v) (..., N).

    Returns the new (s, d, gamma, v). The one home of a step's motion: the environment
    moves every vehicle with it, and the safety bounds predict the ego's path with it.
    """
    h = dt / substeps

    def substep(_, kin):
        s, d, g, v = kin
        a = longitudinal_control(v_ref - v, v, params, h)
        delta = lateral_control(d_ref - d, road, s, d, g, v, length, params, h)
        return rk4_step(road, s, d, g, v, a, delta, length, params.lr_frac, h)

    return jax.lax.fori_loop(0, substeps, substep, tuple(kin))
