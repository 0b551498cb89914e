"""`optdrive bench safety`: random masters in every mode, the IDM/MOBIL ego and the sweep
driver (full lateral authority, edge to edge: `rollout.SweepPolicy`), on traffic from calm
to dense; counts ego collisions, bound violations, collisions between other
vehicles and lane changes per cell.

Cells: road preset x traffic mix (sim.config.TRAFFIC_MIXES) x density, plus the cut-in
scenario on each road (episodes of CUT_IN_STEPS, so that every environment meets the
cut-in many times).

By default (`--no-safety-off-too` to skip) the same random masters also drive with the
safety layer off (physical limits only, options unconstrained), so its effect is a measured
figure. A line per cell group and driver goes to stderr as it is measured.
Lane changes are measured the same way in every mode, from the ego's lateral motion, as
everywhere (`optdrive.rollout.metrics.lane_change_steps`).
"""

from __future__ import annotations

import json as jsonlib
import sys
import time
from dataclasses import dataclass

import jax
import jax.numpy as jnp

from optdrive.options.hierarchy import HierarchicalEnv
from optdrive.options.modes import MODES
from optdrive.rollout import fixed_policy, rollout
from optdrive.rollout.metrics import lane_change_steps
from optdrive.sim import EnvParams, SimConfig
from optdrive.sim.config import TRAFFIC_MIXES, at_density, traffic_mix
from optdrive.sim.env import Env
from optdrive.sim.road import ROAD_PRESETS

CUT_IN_STEPS = 150
"""Episode length (steps) of the cut-in cells: the cut-in is over within a few seconds."""
ROADS = ("circuit", "hwsim")
"""The road presets with curves (the paper's 3-lane highway of straight and curved parts)."""
FIXED_DRIVERS = ("idm", "sweep")
"""Fixed drivers of the continuous mode (`rollout.fixed_policy`); the modes get random masters."""
DRIVERS = (*MODES, *FIXED_DRIVERS)


def _cell_runner(env: Env, driver: str, steps: int):
    """jit(run(keys (B,), params batched (B,))) -> per-env totals, for one driver: counts
    (B, 6) (ego collisions, bound violations, lane changes started, completed, steps with
    collisions between others, those collisions) and the completed changes' time (B,) (s)."""
    fixed = driver in FIXED_DRIVERS
    mode = "continuous" if fixed else driver
    he = HierarchicalEnv(env, mode)
    policy = fixed_policy(driver if fixed else "random", env, mode)

    def run_one(key, params):
        tr = rollout(he, policy, key, steps, params=params, autoreset=True)
        lc = lane_change_steps(tr.d, tr.alive, tr.first, env.road, env.config.dt)
        parts = (
            tr.collision,
            tr.violation,
            lc["started"],
            lc["completed"],
            tr.other_collisions > 0,
            tr.other_collisions,
        )
        counts = jnp.stack([jnp.sum(x, dtype=jnp.int32) for x in parts])
        return counts, jnp.sum(lc["time"])

    return jax.jit(jax.vmap(run_one))


@dataclass
class SafetyBench:
    """Safety of random masters (and the IDM/MOBIL ego) across roads, traffic and densities."""

    steps: int = 20_000
    """Environment steps per driver, spread evenly over the cells and their environments."""
    densities: tuple[float, ...] = (2.0, 10.0, 20.0, 30.0, 40.0)
    """Traffic densities (vehicles / km / lane) of the cells."""
    traffic: tuple[str, ...] = ("mixed",)
    """Traffic mixes (see sim.config.TRAFFIC_MIXES): mixed, idm, rule, fast, spread; or all."""
    roads: tuple[str, ...] = ROADS
    """Road presets (circuit, hwsim, straight); each also gets a cut-in cell."""
    cut_in: bool = True
    """Add a cut-in scenario cell per road."""
    envs: int = 8
    """Environments per cell (at the default steps, each runs for a whole 5000-step episode
    at --steps 2000000)."""
    drivers: tuple[str, ...] = DRIVERS
    """Which drivers: continuous, options, combined, hybrid (random masters), idm, sweep."""
    safety_off_too: bool = True
    """Also run the random masters with the safety layer off and report their collisions
    (--no-safety-off-too: only with it on)."""
    seed: int = 0
    json: bool = False
    """Print one JSON object instead of a table."""


def _check(cfg: SafetyBench) -> tuple[str, ...]:
    """Validate `cfg`; returns the traffic mixes with 'all' expanded."""
    for d in cfg.drivers:
        if d not in DRIVERS:
            raise ValueError(f"drivers: {d!r} is not one of {DRIVERS}")
    traffic = tuple(TRAFFIC_MIXES) if "all" in cfg.traffic else tuple(cfg.traffic)
    for m in traffic:
        if m not in TRAFFIC_MIXES:
            raise ValueError(f"traffic: {m!r} is not one of {(*TRAFFIC_MIXES, 'all')}")
    for r in cfg.roads:
        if r not in ROAD_PRESETS:
            raise ValueError(f"roads: {r!r} is not one of {sorted(ROAD_PRESETS)}")
    if cfg.steps < 1:
        raise ValueError(f"steps={cfg.steps}: must be >= 1")
    if cfg.envs < 1:
        raise ValueError(f"envs={cfg.envs}: must be >= 1")
    if not cfg.densities or not traffic or not cfg.roads:
        raise ValueError("densities, traffic and roads: each needs at least one value")
    if min(cfg.densities) < 0:
        raise ValueError(f"densities={cfg.densities}: a density must be >= 0")
    return traffic


def _groups(cfg: SafetyBench, road: str, traffic: tuple[str, ...]):
    """[(env, cell labels [(scenario, traffic, density)], per-cell EnvParams)] of one road.

    One group per density, its arrays sized for that density (a calm road does not pay
    for the vehicles of a dense one), and one for the cut-in scenario.
    """
    groups = []
    for x in cfg.densities:  # at least the ego and one other vehicle
        env = Env(*at_density(SimConfig(road=road, n_vehicles=2), EnvParams(), x))
        mixes = [traffic_mix(env.default_params, m) for m in traffic]
        groups.append((env, [("random", m, float(x)) for m in traffic], mixes))
    if cfg.cut_in:
        cut = Env(SimConfig(road=road, n_vehicles=2, scenario="cut_in"))
        p = cut.default_params.replace(max_steps=CUT_IN_STEPS)
        groups.append((cut, [("cut_in", "-", 0.0)], [p]))
    return groups


def _batched(per_cell, envs: int, layer: float):
    """Stack per-cell EnvParams into one batch (cells x envs,) with safety_layer set."""
    rows = [p.replace(safety_layer=layer) for p in per_cell for _ in range(envs)]
    return jax.tree_util.tree_map(lambda *xs: jnp.asarray(xs), *rows)


def run_safety_bench(cfg: SafetyBench) -> dict:
    traffic = _check(cfg)
    groups = [g for r in cfg.roads for g in _groups(cfg, r, traffic)]
    n_cells = sum(len(labels) for _, labels, _ in groups)
    t_steps = max(1, cfg.steps // (n_cells * cfg.envs))
    runs = [(d, 1.0) for d in cfg.drivers]
    if cfg.safety_off_too:
        runs += [(d, 0.0) for d in cfg.drivers if d != "idm"]
    cells, t0, done_runs = [], time.perf_counter(), 0
    for gi, (env, labels, per_cell) in enumerate(groups):
        runners = {}  # one compiled program per driver: the safety layer is a traced param
        for driver, layer in runs:
            if driver not in runners:
                runners[driver] = _cell_runner(env, driver, t_steps)
            params = _batched(per_cell, cfg.envs, layer)
            key = jax.random.fold_in(jax.random.PRNGKey(cfg.seed), gi)
            keys = jax.random.split(key, len(labels) * cfg.envs)
            cnt, lc_time = jax.device_get(runners[driver](keys, params))
            done_runs += 1
            where = labels[0][0] if labels[0][0] == "cut_in" else f"density {labels[0][2]:g}"
            print(
                f"bench safety: {done_runs}/{len(groups) * len(runs)} {env.config.road} "
                f"{where}, {driver} (safety {'on' if layer else 'off'}): "
                f"{int(cnt[:, 0].sum())} ego collisions, {time.perf_counter() - t0:.0f} s",
                file=sys.stderr,
                flush=True,
            )
            for i, (scenario, mix, density) in enumerate(labels):
                sl = slice(i * cfg.envs, (i + 1) * cfg.envs)
                c = cnt[sl].sum(0)
                done = int(c[3])
                cells.append(
                    {
                        "driver": driver,
                        "safety_layer": bool(layer),
                        "road": env.config.road,
                        "scenario": scenario,
                        "traffic": mix,
                        "density": density,
                        "vehicles": env.config.n_vehicles,
                        "steps": int(t_steps * cfg.envs),
                        "ego_collisions": int(c[0]),
                        "bound_violations": int(c[1]),
                        "lane_changes_started": int(c[2]),
                        "lane_changes_completed": done,
                        "mean_lane_change_s": float(lc_time[sl].sum() / done) if done else None,
                        "steps_with_other_collisions": int(c[4]),
                        "other_collisions": int(c[5]),
                    }
                )
    safe_cells = [c for c in cells if c["safety_layer"]]
    off = [c for c in cells if not c["safety_layer"]]

    def total(cs, k):
        return sum(c[k] for c in cs)

    out = {
        "benchmark": "safety",
        "steps_per_driver": int(t_steps * cfg.envs * n_cells),
        "steps_per_cell": int(t_steps * cfg.envs),
        "steps_per_env": t_steps,
        "roads": list(cfg.roads),
        "traffic": list(traffic),
        "densities": [float(x) for x in cfg.densities],
        "wall_s": time.perf_counter() - t0,
        "ego_collisions_with_safety": total(safe_cells, "ego_collisions"),
        "bound_violations_with_safety": total(safe_cells, "bound_violations"),
        "other_collisions_with_safety": total(safe_cells, "other_collisions"),
        "ego_collisions_without_safety": total(off, "ego_collisions") if off else None,
        "collisions_per_1000_steps_without_safety": (
            1000.0 * total(off, "ego_collisions") / total(off, "steps") if off else None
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
        ("driver", "driver", 10),
        ("safety_layer", "safety", 6),
        ("road", "road", 7),
        ("traffic", "traffic", 7),
        ("density", "density", 7),
        ("steps", "steps", 8),
        ("ego_collisions", "crashes", 7),
        ("bound_violations", "bound_viol", 10),
        ("other_collisions", "other_coll", 10),
        ("lane_changes_started", "lc_start", 8),
        ("lane_changes_completed", "lc_done", 8),
        ("mean_lane_change_s", "lc_time_s", 9),
    ]
    print(f"{out['steps_per_driver']:,} steps per driver ({out['steps_per_env']} per environment)")
    print(" ".join(f"{h:>{w}s}" for _, h, w in cols))
    for c in out["cells"]:
        row = []
        for k, _, w in cols:
            v = "cut_in" if k == "traffic" and c["scenario"] == "cut_in" else c[k]
            if isinstance(v, float):
                row.append(f"{v:>{w}.2f}")
            else:
                row.append(f"{'-' if v is None else v!s:>{w}s}")
        print(" ".join(row))
    print(
        f"with safety: {out['ego_collisions_with_safety']} ego collisions, "
        f"{out['bound_violations_with_safety']} bound violations, "
        f"{out['other_collisions_with_safety']} collisions between other vehicles; without: "
        f"{out['ego_collisions_without_safety']} ego collisions "
        f"({out['collisions_per_1000_steps_without_safety']} per 1000 steps)"
    )
