"""`optdrive bench safety`: random masters in every mode, and the IDM/MOBIL ego, on traffic
from calm to dense; counts ego collisions, bound violations and lane changes per cell.

With `--no-safety-too`, the same random masters also drive with the safety layer off
(physical limits only, options unconstrained), so its effect is a measured figure.
Lane changes are measured the same way in every mode, from the ego's lateral motion: one
starts when the ego leaves the band |c0| < 0.25 m around its lane centre and completes
when it is centred (|c0| < 0.05 m, the options' tolerance) in another lane; coming back
centred to the same lane abandons it. Its time runs from the last step the ego was
centred in the old lane to the first step it is centred in the new one.
"""

from __future__ import annotations

import json as jsonlib
import time
from dataclasses import dataclass, field

import jax
import jax.numpy as jnp

from optdrive.agents.idm_ego import idm_ego_action
from optdrive.options.hierarchy import MODES, HierarchicalEnv, random_master
from optdrive.sim import EnvParams, SimConfig
from optdrive.sim.config import max_vehicles_for_density
from optdrive.sim.env import Env

BAND = 0.25
"""Leaving this distance (m) from the lane centre starts a lane change."""
CENTRED = 0.05
"""Within this distance (m) of a lane centre the ego is centred (start and end times)."""


def _lane_and_offset(road, d):
    lane = road.lane_of(d)
    return lane, jnp.abs(road.lane_center(lane) - d)


def _cell_runner(env: Env, driver: str, steps: int):
    """jit(run(keys (B,), params batched (B,))) -> per-env totals, for one driver."""
    road = env.road
    h = HierarchicalEnv(env, "continuous" if driver == "idm" else driver)

    def run_one(key, params):
        k0, k1 = jax.random.split(key)
        _, hs = h.reset(k0, params)
        zero = jnp.zeros((), jnp.int32)
        lane0, _ = _lane_and_offset(road, hs.sim.d[0])
        # tracker: (last centred lane, its step, lane change origin or -1, its start step)
        track0 = (lane0, zero, -jnp.ones((), jnp.int32), zero)
        carry0 = (hs, track0, jnp.zeros(5, jnp.int32), 0.0)

        def body(carry, k):
            hs, (c_lane, c_t, origin, t0), cnt, lc_time = carry
            ka, ks = jax.random.split(k)
            if driver == "idm":
                a = idm_ego_action(env, hs.sim, params)
            else:
                a = random_master(driver, ka, h.action_mask(hs))
            _, hs2, _, term, trunc, info = h.step(ks, hs, a, params)
            tol = 1e-4
            b = info["bounds"]
            viol = (
                (info["dv"] < b[0] - tol)
                | (info["dv"] > b[1] + tol)
                | (info["dd"] < b[2] - tol)
                | (info["dd"] > b[3] + tol)
            )
            t = hs.sim.t + 1
            lane, off = _lane_and_offset(road, hs2.sim.d[0])
            centred = off < CENTRED
            start = (origin < 0) & (off >= BAND)
            arrive = (origin >= 0) & centred
            done_lc = arrive & (lane != origin)
            lc_time = lc_time + jnp.where(done_lc, (t - t0) * env.config.dt, 0.0)
            t0 = jnp.where(start, c_t, t0)
            origin = jnp.where(start, c_lane, jnp.where(arrive, -1, origin))
            c_lane = jnp.where(centred, lane, c_lane)
            c_t = jnp.where(centred, t, c_t)
            ended = term | trunc  # the tracker restarts with the next episode
            lane_r, _ = _lane_and_offset(road, hs2.sim.d[0])
            track = (
                jnp.where(ended, lane_r, c_lane),
                jnp.where(ended, 0, c_t),
                jnp.where(ended, -1, origin),
                t0,
            )
            add = jnp.stack(
                [term, viol, start & ~ended, done_lc & ~ended, info["other_collisions"] > 0]
            ).astype(jnp.int32)
            return (hs2, track, cnt + add, lc_time), None

        carry, _ = jax.lax.scan(body, carry0, jax.random.split(k1, steps))
        return carry[2], carry[3]

    return jax.jit(jax.vmap(run_one))


@dataclass
class SafetyBench:
    """Safety of random masters (and the IDM/MOBIL ego) across traffic densities."""

    steps: int = 20_000
    """Environment steps per driver (spread evenly over densities and environments)."""
    densities: tuple[float, ...] = (2.0, 5.0, 10.0, 20.0, 30.0)
    """Traffic densities (vehicles / km / lane) of the cells."""
    envs: int = 16
    """Environments per density (the batch is envs x densities)."""
    drivers: tuple[str, ...] = field(default_factory=lambda: (*MODES, "idm"))
    """Which drivers: continuous, options, combined, hybrid, idm."""
    no_safety_too: bool = True
    """Also run the random masters with the safety layer off and report their collisions."""
    road: str = "circuit"
    """Road preset."""
    seed: int = 0
    json: bool = False
    """Print one JSON object instead of a table."""


def run_safety_bench(cfg: SafetyBench) -> dict:
    for d in cfg.drivers:
        if d not in (*MODES, "idm"):
            raise ValueError(f"drivers: {d!r} is not one of {(*MODES, 'idm')}")
    if cfg.steps < 1 or cfg.envs < 1 or not cfg.densities:
        raise ValueError(f"steps={cfg.steps}, envs={cfg.envs}, densities={cfg.densities}: bad")
    if min(cfg.densities) < 0:
        raise ValueError(f"densities={cfg.densities}: a density must be >= 0")
    base = SimConfig(road=cfg.road)
    n = max(max_vehicles_for_density(base, max(cfg.densities)), 2)
    env = Env(SimConfig(road=cfg.road, n_vehicles=n), EnvParams(density_max=max(cfg.densities)))
    nd = len(cfg.densities)
    batch = nd * cfg.envs
    t_steps = max(1, cfg.steps // batch)
    dens = jnp.repeat(jnp.asarray(cfg.densities, jnp.float32), cfg.envs)
    runs = [(d, 1.0) for d in cfg.drivers]
    if cfg.no_safety_too:
        runs += [(d, 0.0) for d in cfg.drivers if d != "idm"]
    cells, t0 = [], time.perf_counter()
    for driver, layer in runs:
        params = jax.vmap(
            lambda x, layer=layer: env.default_params.replace(
                density_min=x, density_max=x, safety_layer=layer
            )
        )(dens)
        keys = jax.random.split(jax.random.PRNGKey(cfg.seed), batch)
        cnt, lc_time = jax.device_get(_cell_runner(env, driver, t_steps)(keys, params))
        for i, density in enumerate(cfg.densities):
            sl = slice(i * cfg.envs, (i + 1) * cfg.envs)
            c = cnt[sl].sum(0)
            done = int(c[3])
            cells.append(
                {
                    "driver": driver,
                    "safety_layer": bool(layer),
                    "density": float(density),
                    "steps": int(t_steps * cfg.envs),
                    "ego_collisions": int(c[0]),
                    "bound_violations": int(c[1]),
                    "lane_changes_started": int(c[2]),
                    "lane_changes_completed": done,
                    "mean_lane_change_s": float(lc_time[sl].sum() / done) if done else None,
                    "steps_with_other_collisions": int(c[4]),
                }
            )
    safe_cells = [c for c in cells if c["safety_layer"]]
    off = [c for c in cells if not c["safety_layer"]]
    out = {
        "benchmark": "safety",
        "steps_per_driver": int(t_steps * batch),
        "vehicles": n,
        "road": cfg.road,
        "wall_s": time.perf_counter() - t0,
        "ego_collisions_with_safety": sum(c["ego_collisions"] for c in safe_cells),
        "bound_violations_with_safety": sum(c["bound_violations"] for c in safe_cells),
        "ego_collisions_without_safety": sum(c["ego_collisions"] for c in off) if off else None,
        "collisions_per_1000_steps_without_safety": (
            1000.0 * sum(c["ego_collisions"] for c in off) / sum(c["steps"] for c in off)
            if off
            else None
        ),
        "cells": cells,
    }
    if cfg.json:
        print(jsonlib.dumps(out))
    else:
        _table(out)
    return out


def _table(out):
    cols = [
        ("driver", 10),
        ("safety_layer", 6),
        ("density", 7),
        ("steps", 9),
        ("ego_collisions", 9),
        ("bound_violations", 9),
        ("lane_changes_started", 9),
        ("lane_changes_completed", 9),
        ("mean_lane_change_s", 9),
    ]
    heads = ["driver", "safety", "density", "steps", "crashes", "bound_viol", "lc_start", "lc_done"]
    print(
        f"{out['steps_per_driver']:,} steps per driver, {out['vehicles']} vehicles, {out['road']}"
    )
    print(" ".join(f"{h:>{w}s}" for h, (_, w) in zip(heads + ["lc_time_s"], cols, strict=True)))
    for c in out["cells"]:
        cells = []
        for k, w in cols:
            v = c[k]
            if isinstance(v, float):
                cells.append(f"{v:>{w}.2f}")
            else:
                cells.append(f"{'-' if v is None else v!s:>{w}s}")
        print(" ".join(cells))
    print(
        f"with safety: {out['ego_collisions_with_safety']} ego collisions, "
        f"{out['bound_violations_with_safety']} bound violations; without: "
        f"{out['ego_collisions_without_safety']} ego collisions "
        f"({out['collisions_per_1000_steps_without_safety']} per 1000 steps)"
    )
