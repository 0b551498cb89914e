"""Lateral reference of the lane-change option: a lateral-speed profile over the remaining error.

Why a profile of position only. With `lateral_control`, one MDP step moves the vehicle
laterally by (almost exactly, see the gain below) dt * g(v, l) * dd, whatever the heading
error gamma: delta_nom cancels gamma over the step (deadbeat). So the reference dd of a
step *is* that step's lateral speed u = g dd, and the closed loop is the first-order map
    e_{k+1} = e_k - dt * u(e_k).
A desired lateral speed u(e) that is a fixed function of e is therefore Markov, monotone
(0 <= dt u(e) < |e|) and free of overshoot by construction; the lateral acceleration is
(u_{k+1} - u_k) / dt, set by the slope of the profile.

gamma is accepted for the option interface but not used: it is not a usable estimate of
the lateral speed. In a curve the lane-keeping equilibrium is gamma = -kappa l_r (the body
points outwards while the velocity follows the lane), so v sin(gamma) reads about
-v kappa l_r = -0.36 .. -0.45 m/s at 30 m/s in the circuit's R = 150 m curves (l = 4 .. 5 m),
several times the per-step speed change a dt = 0.1 m/s; and even on a straight it lags the
lateral speed (gamma_{k+1} = rho gamma_k + 2 c b_k, c = dt v / (2 l_r), see the gain below).
A rate limit relative to v sin(gamma) (tried: a = 1 m/s^2, 30 m/s, l = 4.5 m) never starts a
left change in the left-hand curve, overshoots a right one by 0.49 m and stalls there, and
on the straight peaks at 4.9 m/s^2 with 0.017 m of overshoot.

Profile (x = |e| remaining, E = the road's lane width, D the distance covered assuming the
start was at the old lane's centre):
    D     = max(|E - x| - h, 0)
    u_acc = sqrt(u0^2 + 2 a D),   u0 = sigma A_LAT dt  (= a dt above V_KNEE)
    u_dec = a tau (sqrt(1 + 2 x / (a tau^2)) - 1)     (~ x / tau near 0, ~ sqrt(2 a x) far)
    u     = sign(e) min(u_peak, u_acc, u_dec)
u_acc ramps the speed up at a from the kick u0 (the first step's second difference of d is
u0 / dt = sigma A_LAT <= A_LAT); u_dec brakes at a u / (u + a tau) < a and ends as the
proportional approach e_{k+1} = e_k (1 - dt / tau): the last 0.05 m is reached
geometrically, without overshoot even if the real gain were up to tau / dt = 2.5 times the
modelled one.
h = 0.05 m (the termination tolerance) is a dead zone around E, crossed at u0: a start
anywhere within 5 cm of the old lane's centre (where the previous lane change ended, on
either side) ramps from u0 instead of jumping; it costs 0.5 s of a start at the centre.
For x > E + h (not produced by the option targets, which keep |e| <= E + eps_d) u_acc grows
again with x, so a larger error starts at once instead of creeping.

Speed law. Above V_KNEE = 15 m/s the manoeuvre is time-based (a = 1 m/s^2,
u_peak = 1.05 m/s, tau = 0.25 s: 5.0 s for 3.6 m at any speed, like human lane changes whose
duration barely depends on speed; the peak lateral acceleration stays a); below, the path
shape of 15 m/s is kept (u_peak, u0 and a scale with sigma = v / V_KNEE, sigma and sigma^2,
tau with 1 / sigma), so the duration is 5 s * 15 / v, the peak heading stays u_peak / V_KNEE =
0.07 rad and the lateral acceleration falls as (v / V_KNEE)^2.

Gain. The lateral speed produced in one step per metre of dd is
    g(v, l) = v k_d lr_frac (1 + dt v / (2 l_r)),   l_r = lr_frac l
(beta = lr_frac k_d dd on top of beta_nom, amplified by the heading it builds up during
the step); measured 1.98 / 1.80 m/s per m at 30 m/s for l = 4 / 5 m, 0.77 / 0.72 at 15 m/s,
within 0.3 % on the straight and the curve while the steering does not saturate.

Lateral acceleration is measured as the second difference of d over the steps,
(d_{k+1} - 2 d_k + d_{k-1}) / dt^2: within a step v sin(gamma + beta) jumps whenever beta
(an input) does, so its derivative is not a meaningful comfort measure here.

Starting off-centre (|e| < E - 0.05) the profile resumes at the speed a full lane change has
at that e: seamless when the vehicle was mid-manoeuvre, a one-step jump of up to u_peak in
lateral speed when it was not moving laterally (monotone and without overshoot anyway;
measured second differences 10.5 m/s^2 from rest at e = 2.0 m, 5.6 m/s^2 at e = 0.3 m).
A step that straddles a curvature change (curve entry or exit) moves d by ~0.02 m in
lane keeping too (delta_nom uses the curvature at the step's start): 2.7 m/s^2 there.
"""

from __future__ import annotations

import jax.numpy as jnp

A_LAT = 1.0
"""Design lateral acceleration (m/s^2) of the ramps above V_KNEE (the limit is 1.5)."""
U_PEAK = 1.05
"""Peak lateral speed (m/s) above V_KNEE; sets the 5 s duration at 30 m/s."""
TAU = 0.25
"""Time constant (s) of the final proportional approach above V_KNEE."""
V_KNEE = 15.0
"""Speed (m/s) below which the path shape, instead of the timing, is kept."""
DEAD_ZONE = 0.05
"""Starts within this distance (m) of E ramp from the kick u0 (the termination tolerance)."""


def lateral_speed_gain(v, length, params, dt):
    """Lateral speed (m/s) produced in one step of `dt` per metre of dd by `lateral_control`."""
    lr = params.lr_frac * length
    return v * params.k_d * params.lr_frac * (1.0 + 0.5 * dt * v / lr)


def desired_lateral_speed(e, v, dt, lane_width):
    """Lateral speed (m/s, signed like e) of the lane-change profile at remaining error e;
    lane_width: the lane-change size E (m, the road's): the ramp assumes the start was this
    far from the target."""
    sigma = jnp.clip(v / V_KNEE, 0.0, 1.0)
    a = A_LAT * sigma**2
    u_peak = U_PEAK * sigma
    tau = TAU / jnp.maximum(sigma, 1e-3)
    x = jnp.abs(e)
    covered = jnp.maximum(jnp.abs(lane_width - x) - DEAD_ZONE, 0.0)
    u0 = A_LAT * sigma * dt
    u_acc = jnp.sqrt(u0**2 + 2.0 * a * covered)
    a_tau = jnp.maximum(a * tau, 1e-9)
    u_dec = a_tau * (jnp.sqrt(1.0 + 2.0 * x / (a_tau * tau)) - 1.0)
    return jnp.sign(e) * jnp.minimum(jnp.minimum(u_peak, u_acc), u_dec)


def lane_change_reference(e, v, gamma, length, params, dt, *, lane_width):
    """Lateral reference dd (m) of the lane-change option this step.

    e = d_T - d (m) remaining lateral error, v (m/s), gamma (rad, unused: see the module
    docstring), vehicle length (m), EnvParams, step dt (s), lane_width (m) the road's
    (`Road.lane_width`, the lane-change size E). Pure, Markov, broadcasts over
    arrays: dd = u(e, v) / g(v, length), u the lateral-speed profile, g the controller's
    one-step lateral-speed gain.
    """
    del gamma
    u = desired_lateral_speed(e, v, dt, lane_width)
    g = lateral_speed_gain(jnp.maximum(v, 0.1), length, params, dt)
    return u / g
