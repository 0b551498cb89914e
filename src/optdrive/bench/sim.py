"""Benchmarks: `optdrive bench sim` (and later safety, train).

Timings are taken after compilation, inside one jitted `lax.scan`, best of `repeats`.
The batch is split over the host's devices (one per CPU core, see `cli.main`) with pmap.
`--gym` and `--vector` time the Gymnasium APIs instead: one env, or `batch` envs through
`gymnasium.make_vec` (HighwayVectorEnv), NumPy in and out, one Python call per step.
"""

from __future__ import annotations

import json as jsonlib
import platform
import resource
import sys
import time
from dataclasses import dataclass

import jax
import jax.numpy as jnp
import numpy as np

from optdrive.sim import EnvParams, SimConfig
from optdrive.sim.config import at_density, density_for_vehicles
from optdrive.sim.env import Env


def peak_rss_mb() -> float:
    """Peak resident memory of this process (MiB)."""
    kb = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    return kb / 1024.0 if platform.system() == "Linux" else kb / 2**20


def device_name() -> str:
    devs = jax.devices()
    kind = devs[0].device_kind if hasattr(devs[0], "device_kind") else devs[0].platform
    return f"{devs[0].platform}:{kind} x{len(devs)}"


def full_density_env(vehicles: int, neighbours: str, road: str = "circuit"):
    """An Env whose random scenario fills all `vehicles` slots (ego included)."""
    if vehicles < 1:
        raise ValueError(f"vehicles={vehicles}: must be >= 1")
    config = SimConfig(n_vehicles=vehicles, neighbours=neighbours, road=road)
    config, params = at_density(config, EnvParams(), density_for_vehicles(config, vehicles))
    return Env(config, params), params


def _sim_runner(env: Env, params, batch: int, steps: int, n_dev: int):
    per = batch // n_dev

    def run(states, key):
        def body(st, k):
            ka, ks = jax.random.split(k)
            actions = jax.random.uniform(ka, (per, 2), minval=-1.0, maxval=1.0)
            _, st, r, *_ = env.step_batch(jax.random.split(ks, per), st, actions, params)
            return st, jnp.sum(r)

        return jax.lax.scan(body, states, jax.random.split(key, steps))

    return jax.pmap(run) if n_dev > 1 else jax.jit(run)


def sim_throughput(vehicles=50, batch=256, steps=200, neighbours="sorted", repeats=3, devices=0):
    """Env-steps per second of `batch` environments with `vehicles` vehicles each."""
    env, params = full_density_env(vehicles, neighbours)
    avail = jax.local_device_count()
    n_dev = min(devices or avail, avail)
    while batch % n_dev:
        n_dev -= 1
    keys = jax.random.split(jax.random.PRNGKey(0), batch)
    _, states = env.reset_batch(keys, params)
    assert int(np.asarray(states.valid.sum(-1)).min()) == vehicles
    run_keys = jax.random.split(jax.random.PRNGKey(1), n_dev)
    if n_dev > 1:
        states = jax.tree_util.tree_map(lambda x: x.reshape((n_dev, -1) + x.shape[1:]), states)
    else:
        run_keys = run_keys[0]
    run = _sim_runner(env, params, batch, steps, n_dev)
    t0 = time.perf_counter()
    states, rs = jax.block_until_ready(run(states, run_keys))
    compile_s = time.perf_counter() - t0
    # a second untimed call: its inputs are the first call's outputs, whose placement can
    # differ from the initial arrays and trigger one more compilation
    states, rs = jax.block_until_ready(run(states, run_keys))
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        states, rs = jax.block_until_ready(run(states, run_keys))
        times.append(time.perf_counter() - t0)
    best = min(times)
    return {
        "benchmark": "sim",
        "env_steps_per_s": batch * steps / best,
        "env_steps_per_s_median": batch * steps / float(np.median(times)),
        "sim_seconds_per_s": batch * steps * env.config.dt / best,
        "batch": batch,
        "vehicles": vehicles,
        "steps": steps,
        "neighbours": neighbours,
        "devices_used": n_dev,
        "device": device_name(),
        "compile_plus_first_run_s": compile_s,
        "peak_rss_mb": peak_rss_mb(),
        "finite": bool(np.isfinite(np.asarray(rs)).all()),
    }


def gym_throughput(vehicles=50, steps=1000, repeats=3, seed=0):
    """Single-environment steps per second through the Gymnasium API (random actions).

    Best (and median) of `repeats` runs of `steps` steps, after a warm-up step.
    """
    import gymnasium

    from optdrive.runtime.registration import HIGHWAY_ID, register_gym_envs

    register_gym_envs()

    env, params = full_density_env(vehicles, "sorted")
    genv = gymnasium.make(HIGHWAY_ID, config=env.config, params=params)
    genv.reset(seed=seed)
    genv.action_space.seed(seed)
    actions = [genv.action_space.sample() for _ in range(steps)]
    genv.step(actions[0])  # compile
    rates = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        for a in actions:
            _, _, term, trunc, _ = genv.step(a)
            if term or trunc:
                genv.reset()
        rates.append(steps / (time.perf_counter() - t0))
    genv.close()
    return {
        "benchmark": "sim_gym",
        "gym_steps_per_s": max(rates),
        "gym_steps_per_s_median": float(np.median(rates)),
        "vehicles": vehicles,
        "steps": steps,
        "repeats": repeats,
        "device": device_name(),
        "peak_rss_mb": peak_rss_mb(),
    }


def vector_throughput(vehicles=50, batch=256, steps=200, repeats=3, devices=0, seed=0):
    """Env-steps per second of `batch` envs through the Gymnasium vector API (random
    actions drawn beforehand, NumPy in and out, autoresets included).

    Best (and median) of `repeats` runs of `steps` vector steps, after two warm-up steps
    (the first compiles; the second sees the first's output placement)."""
    import gymnasium

    from optdrive.runtime.registration import HIGHWAY_ID, register_gym_envs

    register_gym_envs()

    env, params = full_density_env(vehicles, "sorted")
    venv = gymnasium.make_vec(
        HIGHWAY_ID,
        num_envs=batch,
        vectorization_mode="vector_entry_point",
        config=env.config,
        params=params,
        devices=devices or None,
    )
    venv.reset(seed=seed)
    venv.action_space.seed(seed)
    actions = [venv.action_space.sample() for _ in range(steps)]
    t0 = time.perf_counter()
    venv.step(actions[0])
    compile_s = time.perf_counter() - t0
    venv.step(actions[1 % steps])
    times, ended = [], 0
    for _ in range(repeats):
        t0 = time.perf_counter()
        for a in actions:
            _, rewards, term, trunc, _ = venv.step(a)
            ended += int(np.count_nonzero(term | trunc))
        times.append(time.perf_counter() - t0)
    used = venv.unwrapped.devices_used
    venv.close()
    best = min(times)
    return {
        "benchmark": "sim_vector",
        "env_steps_per_s": batch * steps / best,
        "env_steps_per_s_median": batch * steps / float(np.median(times)),
        "batch": batch,
        "vehicles": vehicles,
        "steps": steps,
        "repeats": repeats,
        "episodes_ended": ended,
        "devices_used": used,
        "device": device_name(),
        "compile_plus_first_step_s": compile_s,
        "peak_rss_mb": peak_rss_mb(),
        "finite": bool(np.isfinite(rewards).all()),
    }


@dataclass
class SimBench:
    """Simulator throughput: env-steps/s inside lax.scan after compilation."""

    vehicles: int = 50
    """Vehicles per environment (ego included); the density is set so all slots are used."""
    batch: int | None = None
    """Environments stepped together; default: a table over 1, 16, 256, 1024 (256 with --json)."""
    steps: int = 200
    """Steps per timed run."""
    repeats: int = 3
    """Timed runs; the best is reported (median too)."""
    neighbours: str = "sorted"
    """Neighbour search: 'sorted', 'pairwise', or 'both' (compared side by side)."""
    devices: int = 0
    """Host devices to split the batch over (0: all; one per CPU core)."""
    json: bool = False
    """Print one JSON object instead of a table."""
    gym: bool = False
    """Measure single-env steps/s through the Gymnasium API instead."""
    vector: bool = False
    """Measure env-steps/s of `batch` envs (default 256; table: 16, 256, 1024) through the
    Gymnasium vector API (make_vec, NumPy in and out) instead."""


def run_sim_bench(cfg: SimBench) -> dict | list:
    if cfg.neighbours not in ("sorted", "pairwise", "both"):
        raise ValueError(f"neighbours={cfg.neighbours!r}: must be sorted, pairwise or both")
    if cfg.steps < 1 or cfg.repeats < 1:
        raise ValueError(f"steps={cfg.steps}, repeats={cfg.repeats}: both must be >= 1")
    if cfg.gym and cfg.vector:
        raise ValueError("gym and vector: choose one of --gym and --vector")
    if cfg.batch is not None and cfg.batch < 1:
        raise ValueError(f"batch={cfg.batch}: must be >= 1 (leave it out for the table)")
    if cfg.vector:
        batches = [cfg.batch] if cfg.batch is not None else ([256] if cfg.json else [16, 256, 1024])
        rows = []
        for i, b in enumerate(batches):
            rows.append(vector_throughput(cfg.vehicles, b, cfg.steps, cfg.repeats, cfg.devices))
            _progress(i, len(batches), f"vector batch {b}", rows[-1]["env_steps_per_s"])
        cols = ["batch", "env_steps_per_s", "env_steps_per_s_median", "devices_used"]
        _emit(rows, cfg.json, cols + ["peak_rss_mb"])
        return rows[0] if cfg.json else rows
    if cfg.gym:
        res = gym_throughput(cfg.vehicles, steps=max(cfg.steps, 1000), repeats=cfg.repeats)
        _progress(0, 1, "gym", res["gym_steps_per_s"])
        cols = ["gym_steps_per_s", "gym_steps_per_s_median", "vehicles", "steps", "peak_rss_mb"]
        _emit([res], cfg.json, cols)
        return res
    methods = ["sorted", "pairwise"] if cfg.neighbours == "both" else [cfg.neighbours]
    batches = [cfg.batch] if cfg.batch is not None else ([256] if cfg.json else [1, 16, 256, 1024])
    rows, configs = [], [(b, m) for b in batches for m in methods]
    for i, (b, m) in enumerate(configs):
        rows.append(sim_throughput(cfg.vehicles, b, cfg.steps, m, cfg.repeats, cfg.devices))
        _progress(i, len(configs), f"batch {b}, {m}", rows[-1]["env_steps_per_s"])
    if cfg.json and len(rows) > 1:
        out = dict(rows[0])
        out["compare"] = rows
        if len(methods) == 2:
            out["sorted_over_pairwise"] = rows[0]["env_steps_per_s"] / rows[1]["env_steps_per_s"]
        rows = [out]
    cols = ["batch", "neighbours", "env_steps_per_s", "sim_seconds_per_s", "devices_used"]
    _emit(rows, cfg.json, cols + ["peak_rss_mb"])
    return rows[0] if cfg.json else rows


def _progress(i: int, n: int, what: str, rate: float) -> None:
    """A line per measured configuration, on stderr (stdout: the table, or one JSON
    object): a table takes minutes, compilation included."""
    print(f"bench sim: {i + 1}/{n} {what}: {rate:,.0f} steps/s", file=sys.stderr, flush=True)


def _emit(rows, as_json: bool, cols):
    if as_json:
        print(jsonlib.dumps(rows[0]))
        return
    print(f"device: {rows[0]['device']}")
    print("  ".join(f"{c:>18s}" for c in cols))
    for r in rows:
        cells = []
        for c in cols:
            v = r[c]
            cells.append(f"{v:>18,.0f}" if isinstance(v, float) else f"{v!s:>18s}")
        print("  ".join(cells))
