"""A/B of variants of the simulator step, compiled side by side in one process (issue 18).

    python docs/results/bench/sim_step_ab.py base,T,J,L,G,F [rounds]

Each variant is `Env.step_batch` (256 environments, 50 vehicles) in a 50-step `lax.scan`,
compiled after patching the module globals that the step looks up; the variants are then
timed in interleaved rounds (order reversed every other round), so that they see the same
minutes of a host whose speed drifts. Prints us per env-step and the median of the
per-round ratios to the first variant, and each variant's sum of rewards (equal sums
would mean a variant did not take effect). Variants:
- base: the code as it is;
- T: Cephes' float32 polynomials for tan and atan in `slip_angle` and `nominal_steer`
  (in isolation 2 ns per element against 12-14 for jnp.tan and jnp.arctan);
- TB: T with an optimization barrier on its results (computed once, not re-fused);
- J: jnp's tan and atan, with sin(beta) and cos(beta) from tan(beta) (one rsqrt);
- L: the lateral bounds' two bisections as separate (B,) searches in one loop instead of
  a vmapped axis of 2 (a minor dimension of 2 under the env vmap). Kept: since 3d91813 it
  is `safety.lateral_motion_bounds` itself, so L now equals base; `bench/sim_step_ab.txt`
  was measured at 352f8a9, where base still had the vmapped axis;
- G: the bisection replaced by a grid of 2**SEARCH_ITERS + 1 references, evaluated at once;
- F: the traffic's lane decision settled as plain elementwise code (`jnp.where`), as before
  2026-12-23, instead of `traffic._settle_once`'s loop over two halves of the vehicles
  (XLA then fused the decision into its three consumers and computed it three times).
"""

from __future__ import annotations

import sys
import time

import jax
import jax.numpy as jnp
import numpy as np

import optdrive.sim.safety as saf
import optdrive.sim.traffic as tra
import optdrive.sim.vehicle as veh
from optdrive.bench.sim import full_density_env

_PIO4 = (0.78515625, 2.4187564849853515625e-4, 3.77489497744594108e-8)


def poly_tan(x):
    ax = jnp.abs(x)
    far = ax > 0.25 * jnp.pi
    z = ax
    for part in _PIO4:
        z = jnp.where(far, z - 2.0 * part, z)
    zz = z * z
    p = 9.38540185543e-3 * zz + 3.11992232697e-3
    for c in (2.44301354525e-2, 5.34112807005e-2, 1.33387994085e-1, 3.33331568548e-1):
        p = p * zz + c
    t = p * zz * z + z
    t = jnp.where(far, -1.0 / t, t)
    return jnp.where(x < 0.0, -t, t)


def poly_atan(x):
    ax = jnp.abs(x)
    big, mid = ax > 2.414213562373095, ax > 0.4142135623730950
    xr = jnp.where(big, -1.0 / jnp.maximum(ax, 1.0), jnp.where(mid, (ax - 1.0) / (ax + 1.0), ax))
    y0 = jnp.where(big, 0.5 * jnp.pi, jnp.where(mid, 0.25 * jnp.pi, 0.0))
    z = xr * xr
    p = ((8.05374449538e-2 * z - 1.38776856032e-1) * z + 1.99777106478e-1) * z
    y = y0 + (p - 3.33329491539e-1) * z * xr + xr
    return jnp.where(x < 0.0, -y, y)


def trig_variant(tan, atan, barrier):
    keep = jax.lax.optimization_barrier if barrier else (lambda x: x)

    def slip(delta, lr_frac):  # (beta, sin beta, cos beta)
        t = lr_frac * tan(delta)
        cos_b = jax.lax.rsqrt(1.0 + t * t)
        return keep((atan(t), t * cos_b, cos_b))

    def nominal(road, s, d, gamma, v, length, params, dt):
        lr = params.lr_frac * length
        kappa = road.curvature(s)
        kappa_eff = kappa / (1.0 - kappa * (d - 0.5 * road.width))
        half = 0.5 * dt * v
        beta_nom = jnp.clip((-gamma + half * kappa_eff) / (1.0 + half / lr), -0.5, 0.5)
        return keep(atan(tan(beta_nom) / params.lr_frac))

    def derivatives(road, x, a, slip_b, lr):
        beta, sin_b, cos_b = slip_b
        s, d, gamma, v = x
        kappa = road.curvature(road.wrap(s))
        heading = gamma + beta
        s_dot = v * jnp.cos(heading) / (1.0 - kappa * (d - 0.5 * road.width))
        return (s_dot, v * jnp.sin(heading), v * sin_b / lr - kappa * s_dot, a / cos_b)

    return {"slip_angle": slip, "nominal_steer": nominal, "_derivatives": derivatives}


def _search_window(road, params, state, dd_lo, dd_hi, dt, substeps):
    de = state.d[0]
    e_lo, e_hi = de + dd_lo - 0.5 * state.width[0], de + dd_hi + 0.5 * state.width[0]
    a, b = dd_lo, dd_hi
    if substeps == 1:
        nom = saf.nominal_steer(
            road, state.s[0], de, state.gamma[0], state.v[0], state.length[0], params, dt
        )
        a = jnp.clip((-params.steer_max - nom) / params.k_d, dd_lo, dd_hi)
        b = jnp.clip((params.steer_max - nom) / params.k_d, dd_lo, dd_hi)
    return e_lo, e_hi, a, b


def _finish(lo, hi):
    mid, bad = 0.5 * (lo + hi), lo > hi
    return jnp.where(bad, mid, lo), jnp.where(bad, mid, hi)


def bounds_two_searches(road, params, state, dd_lo, dd_hi, dt, substeps):
    e_lo, e_hi, a, b = _search_window(road, params, state, dd_lo, dd_hi, dt, substeps)
    lo_a, hi_a = saf.box_reach(road, params, state, a, dt, substeps)
    lo_b, hi_b = saf.box_reach(road, params, state, b, dt, substeps)

    def step(_, c):
        ha, hb, la, lb = c
        xh, xl = 0.5 * (ha + hb), 0.5 * (la + lb)
        right_h = saf.box_reach(road, params, state, xh, dt, substeps)[1] - e_hi < 0.0
        right_l = saf.box_reach(road, params, state, xl, dt, substeps)[0] - e_lo < 0.0
        return (
            jnp.where(right_h, xh, ha),
            jnp.where(right_h, hb, xh),
            jnp.where(right_l, xl, la),
            jnp.where(right_l, lb, xl),
        )

    ha, _, _, lb = jax.lax.fori_loop(0, saf.SEARCH_ITERS, step, (a, b, a, b))
    hi = jnp.where(hi_b - e_hi <= 0.0, dd_hi, jnp.where(hi_a - e_hi > 0.0, dd_lo, ha))
    lo = jnp.where(lo_a - e_lo >= 0.0, dd_lo, jnp.where(lo_b - e_lo < 0.0, dd_hi, lb))
    return _finish(lo, hi)


def bounds_grid(road, params, state, dd_lo, dd_hi, dt, substeps):
    e_lo, e_hi, a, b = _search_window(road, params, state, dd_lo, dd_hi, dt, substeps)
    g = 2**saf.SEARCH_ITERS
    xs = (a + (b - a) * jnp.arange(g + 1, dtype=jnp.float32) / g).at[-1].set(b)
    lo_e, hi_e = jax.vmap(lambda x: saf.box_reach(road, params, state, x, dt, substeps))(xs)
    idx = jnp.arange(g + 1)
    ih = jnp.max(jnp.where(hi_e - e_hi < 0.0, idx, -1))
    hi = jnp.where(ih < 0, dd_lo, jnp.where(ih == g, dd_hi, xs[jnp.maximum(ih, 0)]))
    il = jnp.min(jnp.where(lo_e - e_lo >= 0.0, idx, g + 1))
    lo = jnp.where(il > g, dd_hi, jnp.where(il == 0, dd_lo, xs[jnp.minimum(il, g)]))
    return _finish(lo, hi)


def settle_fused(centre_lane, new_tgt, ok):
    return jnp.where((centre_lane != new_tgt) & ~ok, centre_lane, new_tgt)


ORIGINAL = {
    (veh, "slip_angle"): veh.slip_angle,
    (veh, "nominal_steer"): veh.nominal_steer,
    (veh, "_derivatives"): veh._derivatives,
    (saf, "nominal_steer"): saf.nominal_steer,
    (saf, "lateral_motion_bounds"): saf.lateral_motion_bounds,
    (tra, "_settle_once"): tra._settle_once,
}
VARIANTS = {
    "base": {},
    "T": trig_variant(poly_tan, poly_atan, barrier=False),
    "TB": trig_variant(poly_tan, poly_atan, barrier=True),
    "J": trig_variant(jnp.tan, jnp.arctan, barrier=False),
    "L": {"lateral_motion_bounds": bounds_two_searches},
    "G": {"lateral_motion_bounds": bounds_grid},
    "F": {"_settle_once": settle_fused},
}


def use(name: str):
    for (mod, attr), fn in ORIGINAL.items():
        setattr(mod, attr, VARIANTS[name].get(attr, fn))


def main(names, rounds: int, batch: int = 256, steps: int = 50):
    env, params = full_density_env(50, "sorted")
    keys = jax.random.split(jax.random.PRNGKey(0), batch)
    _, st0 = env.reset_batch(keys, params)

    def program():
        # a new function per variant: jax caches traces per function, so one `run` for all
        # would give every variant the first one's program
        def run(k, s):
            def body(st, kk):
                a = jax.random.uniform(kk, (batch, 2), minval=-1, maxval=1)
                _, st, r, *_ = env.step_batch(jax.random.split(kk, batch), st, a, params)
                return st, jnp.sum(r)

            return jax.lax.scan(body, s, jax.random.split(k, steps))

        return jax.jit(run).lower(keys[0], st0).compile()

    fns = {}
    for name in names:
        use(name)
        fns[name] = program()
    use("base")
    us = {name: [] for name in names}
    total = {}
    for r in range(rounds):
        for name in names if r % 2 == 0 else names[::-1]:
            jax.block_until_ready(fns[name](keys[0], st0))
            t0 = time.perf_counter()
            _, rewards = jax.block_until_ready(fns[name](keys[1], st0))
            us[name].append((time.perf_counter() - t0) / (steps * batch) * 1e6)
            total[name] = float(np.sum(np.asarray(rewards, np.float64)))
    ref = np.array(us[names[0]])
    for name in names:
        ratio = float(np.median(np.array(us[name]) / ref))
        print(
            f"{name:5s} median {np.median(us[name]):6.2f} us/env-step, ratio {ratio:.3f}, "
            f"reward sum {total[name]:.6f}"
        )


if __name__ == "__main__":
    main(sys.argv[1].split(","), int(sys.argv[2]) if len(sys.argv) > 2 else 8)
