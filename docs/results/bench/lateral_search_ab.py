"""A/B of the lateral bounds' bisection: always 5 steps, or only where a bracket needs it
(issue 18).

    python docs/results/bench/lateral_search_ab.py bare:256,bare:10,options:10,... [rounds]

`safety.lateral_motion_bounds` decides both lateral bounds at the ends of the search window
unless a bracket has a sign change; only then is its bisection's result used. Variants:
- fixed: the bisection as a `fori_loop` of SEARCH_ITERS steps, always (before 2026-12-24);
- early: the shipped `while_loop`, which runs only while some bracket needs it (under vmap:
  while any env of the batch needs it).
Workloads: `bare:B` is `Env.step_batch` (B envs, 50 vehicles, random actions) in a 50-step
scan; `SETUP:R` is the hierarchical env step at the training shape (R seeds under vmap, a
random open master choice, 200 steps; `safe_ab.program`); `train-SETUP:R` is the training
program itself: 1000-step episodes of R seeds after the warm-up episode, so with one
gradient step per env step (1e5 buffers; the output compared is the episode metrics). Each
variant is compiled side by side and timed in interleaved rounds (order reversed every
other round). Prints us per (env- or seed-) step, the median of the per-round ratios to
`fixed`, whether the two programs' outputs (final states, rewards, Safe flags) are equal
bit for bit, and the share of the fixed variant's ego steps whose search result is used.
"""

from __future__ import annotations

import functools
import sys
import time
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

import optdrive.sim.safety as saf
from optdrive.bench.sim import full_density_env

sys.path.insert(0, str(Path(__file__).parent))
from safe_ab import program  # noqa: E402

SHIPPED = saf.lateral_motion_bounds


def fixed_search(road, params, state, dd_lo, dd_hi, dt, substeps, record=None):
    """`lateral_motion_bounds` as it was: the bisection always runs SEARCH_ITERS steps.
    record: optional host callback given whether the search's result is used (a bool)."""
    de, we = state.d[0], state.width[0]
    e_lo, e_hi = de + dd_lo - 0.5 * we, de + dd_hi + 0.5 * we
    a, b = dd_lo, dd_hi
    if substeps == 1:
        nom = saf.nominal_steer(
            road, state.s[0], de, state.gamma[0], state.v[0], state.length[0], params, dt
        )
        a = jnp.clip((-params.steer_max - nom) / params.k_d, dd_lo, dd_hi)
        b = jnp.clip((params.steer_max - nom) / params.k_d, dd_lo, dd_hi)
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

    h_end, _, _, l_end = jax.lax.fori_loop(0, saf.SEARCH_ITERS, step, (a, b, a, b))
    hi = jnp.where(hi_b <= e_hi, dd_hi, jnp.where(hi_a > e_hi, dd_lo, h_end))
    lo = jnp.where(lo_a >= e_lo, dd_lo, jnp.where(lo_b < e_lo, dd_hi, l_end))
    used = ~(hi_b <= e_hi) & ~(hi_a > e_hi) | ~(lo_a >= e_lo) & ~(lo_b < e_lo)
    if record is not None:
        jax.debug.callback(record, used)
    mid, bad = 0.5 * (lo + hi), lo > hi
    return jnp.where(bad, mid, lo), jnp.where(bad, mid, hi)


VARIANTS = {"fixed": fixed_search, "early": SHIPPED}


def bare_program(batch: int, steps: int = 50):
    env, params = full_density_env(50, "sorted")
    keys = jax.random.split(jax.random.PRNGKey(0), batch)
    _, st0 = env.reset_batch(keys, params)

    def run(k, s):  # a new function per variant: jax caches traces per function
        def body(st, kk):
            a = jax.random.uniform(kk, (batch, 2), minval=-1, maxval=1)
            _, st, r, *_ = env.step_batch(jax.random.split(kk, batch), st, a, params)
            return st, jnp.sum(r)

        return jax.lax.scan(body, s, jax.random.split(k, steps))

    return jax.jit(run).lower(keys[0], st0).compile(), (keys, st0), steps * batch


def setup_program(setup: str, seeds: int, steps: int = 200):
    from optdrive.train import TrainConfig, make_train

    trainer = make_train(TrainConfig(setup=setup, seeds=seeds, episodes=2, episode_steps=steps))
    he, params = trainer.henv, trainer.env.default_params
    keys = jax.random.split(jax.random.PRNGKey(0), seeds)
    _, hs0 = jax.vmap(lambda k: he.reset(k, params))(keys)
    return program(he, params, keys, hs0, seeds, steps), (keys, hs0), steps * seeds


def train_program(setup: str, seeds: int, steps: int = 1000):
    from optdrive.train import TrainConfig
    from optdrive.train.loop import Trainer  # not make_train: it shares programs by config

    cfg = TrainConfig(
        setup=setup, seeds=seeds, episodes=40, episode_steps=steps, warmup_steps=steps,
        buffer_size=100_000,
    )  # fmt: skip
    trainer = Trainer(cfg)
    ts = trainer.init(jax.random.PRNGKey(0))
    episode = trainer.episode.lower(ts).compile()
    ts, _ = jax.block_until_ready(episode(ts))  # the warm-up episode: random actions
    held = [ts]  # the episode donates its state: each call trains on from the last one

    def run(*_):
        held[0], metrics = episode(held[0])
        return metrics

    return run, ((None, None), None), steps * seeds


def used_share(make) -> float:
    """Share of ego steps whose search result is used (the fixed variant's program, the
    flags sent to the host by a debug callback: a diagnostic run, not timed)."""
    seen = []
    saf.lateral_motion_bounds = functools.partial(
        fixed_search, record=lambda u: seen.append(np.asarray(u))
    )
    try:
        fn, (keys, st0), _ = make()
        jax.block_until_ready(fn(keys[1], st0))
    finally:
        saf.lateral_motion_bounds = SHIPPED
    return float(np.concatenate([np.ravel(x) for x in seen]).mean())


def bench(workload: str, rounds: int) -> None:
    kind, n = workload.split(":")

    def make():
        if kind == "bare":
            return bare_program(int(n))
        if kind.startswith("train-"):
            return train_program(kind.removeprefix("train-"), int(n))
        return setup_program(kind, int(n))

    fns = {}
    for name, fn in VARIANTS.items():
        saf.lateral_motion_bounds = fn
        try:
            fns[name], (keys, st0), per = make()
        finally:
            saf.lateral_motion_bounds = SHIPPED
    us = {name: [] for name in fns}
    out = {}
    for r in range(rounds):
        for name in list(fns) if r % 2 == 0 else list(fns)[::-1]:
            jax.block_until_ready(fns[name](keys[0], st0))
            t0 = time.perf_counter()
            out[name] = jax.block_until_ready(fns[name](keys[1], st0))
            us[name].append((time.perf_counter() - t0) / per * 1e6)
    leaves = [jax.tree_util.tree_leaves(out[name]) for name in fns]
    same = all(bool(jnp.array_equal(a, b)) for a, b in zip(*leaves, strict=True))
    share = used_share(make) if not kind.startswith("train-") else float("nan")
    ref = np.array(us["fixed"])
    for name in fns:
        ratio = float(np.median(np.array(us[name]) / ref))
        print(
            f"{workload:14s} {name:5s} {np.median(us[name]):7.2f} us/step  ratio {ratio:.3f}  "
            f"outputs equal {same}  search used at {share:.4f} of ego steps",
            flush=True,
        )


if __name__ == "__main__":
    workloads = sys.argv[1].split(",") if len(sys.argv) > 1 else ["bare:256", "continuous:10"]
    rounds = int(sys.argv[2]) if len(sys.argv) > 2 else 8
    for w in workloads:
        bench(w, rounds)
