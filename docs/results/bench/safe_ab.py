"""A/B of how `options.core.safe` evaluates its target states' bounds (issue 18).

    python docs/results/bench/safe_ab.py options,combined,hybrid [rounds]

For each setup: the hierarchical env step at the training shape (10 seeds under `vmap`,
one env each, the paper's training traffic, a uniformly random open master choice), 200
steps in a `lax.scan`, compiled once per variant after patching `core.safe`, then timed
in interleaved rounds (order reversed every other round). Prints us per seed-step, the
median of the per-round ratios to the first variant, and how many of the 200 x 10 x 6
Safe flags differ from the first variant's (0: the same decisions). Variants:
- batch: the K x (I-1) moving target states as one vmapped batch (before 2026-12-23);
- chunks2: the same states in a `lax.map` of 2 chunks (core.SAFE_CHUNKS, shipped);
- chunks4: 4 chunks;
- nosafe: Safe at lambda = 0 only (n_interp = 1): what the target states cost at all
  (not a valid variant: it checks less).
"""

from __future__ import annotations

import sys
import time

import jax
import jax.numpy as jnp
import numpy as np

import optdrive.options.core as oc
from optdrive.train import TrainConfig, make_train

SHIPPED = oc.safe


def safe_batch(road, params, oparams, state, v_t, d_t, d_max, options=tuple(range(6))):
    """`core.safe` as it was: one vmapped batch of the moving target states."""
    lam = jnp.linspace(0.0, 1.0, oparams.n_interp)
    v0, d0 = state.v[0], state.d[0]
    vl = v0 + lam[None, :] * (v_t[:, None] - v0)
    dl = d0 + lam[None, :] * (d_t[:, None] - d0)

    def bounds_at(v, d):
        return jnp.stack(oc.ego_bounds(road, params, state, d_max, ego_vd=(v, d)))

    b = jnp.broadcast_to(state.bounds, (oc.N_OPTIONS, oparams.n_interp, 4))
    moving = np.array([o for o in options if o in oc.MOVING], np.int32)
    if moving.size and oparams.n_interp > 1:
        bm = jax.vmap(jax.vmap(bounds_at))(vl[moving, 1:], dl[moving, 1:])
        b = b.at[moving, 1:].set(bm)
    tol = 1e-4
    ok_v = (v_t[:, None] - vl >= b[..., 0] - tol) & (v_t[:, None] - vl <= b[..., 1] + tol)
    ok_d = (d_t[:, None] - dl >= b[..., 2] - tol) & (d_t[:, None] - dl <= b[..., 3] + tol)
    checked = np.isin(np.arange(oc.N_OPTIONS), np.array(options, np.int32))
    return jnp.all(ok_v & ok_d, axis=1) & checked


def with_chunks(n):
    def safe(*args, **kw):
        old, oc.SAFE_CHUNKS = oc.SAFE_CHUNKS, n
        try:  # read at trace time
            return SHIPPED(*args, **kw)
        finally:
            oc.SAFE_CHUNKS = old

    return safe


def nosafe(road, params, oparams, *args, **kw):
    return SHIPPED(road, params, oparams.replace(n_interp=1), *args, **kw)


VARIANTS = {"batch": safe_batch, "chunks2": with_chunks(2), "chunks4": with_chunks(4)}
VARIANTS["nosafe"] = nosafe


def act(he, k, hs):
    pick = jax.random.categorical(k, jnp.where(hs.mask, 0.0, -1e9))
    if he.mode == "hybrid":
        return (jax.random.uniform(k, (), minval=-1.0, maxval=1.0), pick)
    return pick


def program(he, params, keys, hs0, seeds, steps):
    def run(k, hs):  # a new function per variant: jax caches traces per function
        def body(hs, kk):
            def one(k1, h):
                ka, kb = jax.random.split(k1)
                _, h2, r, *_ = he.step_env(kb, h, act(he, ka, h), params)
                return h2, (r, h2.status.safe)

            hs, (r, safe) = jax.vmap(one)(jax.random.split(kk, seeds), hs)
            return hs, (jnp.sum(r), safe)

        return jax.lax.scan(body, hs, jax.random.split(k, steps))

    return jax.jit(run).lower(keys[0], hs0).compile()


def bench(setup: str, names, rounds: int, seeds: int = 10, steps: int = 200):
    cfg = TrainConfig(setup=setup, seeds=seeds, episodes=2, episode_steps=steps)
    trainer = make_train(cfg)
    he, params = trainer.henv, trainer.env.default_params
    keys = jax.random.split(jax.random.PRNGKey(0), seeds)
    _, hs0 = jax.vmap(lambda k: he.reset(k, params))(keys)
    fns = {}
    for name in names:
        oc.safe = VARIANTS[name]
        try:
            fns[name] = program(he, params, keys, hs0, seeds, steps)
        finally:
            oc.safe = SHIPPED
    us = {name: [] for name in names}
    out = {}
    for r in range(rounds):
        for name in names if r % 2 == 0 else names[::-1]:
            jax.block_until_ready(fns[name](keys[0], hs0))
            t0 = time.perf_counter()
            _, out[name] = jax.block_until_ready(fns[name](keys[1], hs0))
            us[name].append((time.perf_counter() - t0) / (steps * seeds) * 1e6)
    ref = np.array(us[names[0]])
    safe0 = np.asarray(out[names[0]][1])
    for name in names:
        ratio = float(np.median(np.array(us[name]) / ref))
        diff = int(np.sum(np.asarray(out[name][1]) != safe0))
        rsum = float(np.sum(np.asarray(out[name][0], np.float64)))
        print(
            f"{setup:9s} {name:8s} {np.median(us[name]):7.1f} us/seed-step  ratio {ratio:.3f}"
            f"  Safe flags differing {diff:5d} of {safe0.size}  reward sum {rsum:.6f}"
        )


if __name__ == "__main__":
    setups = sys.argv[1].split(",") if len(sys.argv) > 1 else ["options"]
    rounds = int(sys.argv[2]) if len(sys.argv) > 2 else 8
    for s in setups:
        bench(s, list(VARIANTS), rounds)
