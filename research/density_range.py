"""Does training at higher densities change how the option policies drive at 12 and 16?

    python -m research.density_range OUT.json LABEL=RUN_DIR[:SEEDS] ...

Each run's final parameters, seed by seed (SEEDS: how many of its first seeds, default
all), and the IDM/MOBIL ego drive the paper tests' random-traffic episodes (test seed 1,
10 episodes of 5000 steps, the same initial states for every driver) at 8, 12 and 16
vehicles / km / lane, under the first run's EnvParams at each density (the runs compared
must share everything but the training densities). Prints, per density, the mean reward
per step, lane changes per episode, right-lane share and mean speed of each seed and of
IDM/MOBIL; OUT.json keeps the per-seed values. `--episodes` and `--steps` drive the first
episodes and their first steps only; `--densities` others (the traffic's arrays are sized
for the densities given, so its initial states differ).
"""

from __future__ import annotations

import argparse
import json

import jax
import jax.numpy as jnp
import numpy as np

from optdrive.experiments import drive, sweep_test_keys
from optdrive.rollout import IDMPolicy, rollouts
from optdrive.rollout.metrics import episode_metrics
from optdrive.sim.road import make_road
from optdrive.train.trained import TrainedRun

DENSITIES = (8.0, 12.0, 16.0)
TEST_SEED, EPISODES, STEPS = 1, 10, 5000
KEYS = ("reward_mean", "lane_changes", "right_lane_share", "speed_mean")


def _metrics(he, tr):
    sim = he.env.config
    m = episode_metrics(tr, make_road(sim), sim.dt, sim.d_max)
    return {k: np.asarray(m[k], np.float64) for k in KEYS}  # (..., D, E)


def drive_at_densities(
    run: TrainedRun,
    seeds: int | None,
    base_params,
    densities=DENSITIES,
    episodes: int = EPISODES,
    steps: int = STEPS,
):
    """Metrics (S, D, E) of the run's first `seeds` seeds and the matching IDM (D, E)."""
    sim = drive.density_sim(run.config.sim, densities)
    he = drive.scenario_env(sim, base_params, run.config.setup)
    dens = jnp.asarray(densities, jnp.float32)
    params = jax.vmap(lambda x: base_params.replace(density_min=x, density_max=x))(dens)
    _, k_dens = sweep_test_keys(TEST_SEED)  # as the paper's tests

    def at(policy, p, pp):
        return rollouts(he, policy, k_dens, steps, episodes, params=p, policy_params=pp)

    n = len(run.seeds) if seeds is None else seeds
    pp = jax.tree_util.tree_map(lambda x: x[:n], run.params)
    learned = jax.jit(jax.vmap(jax.vmap(lambda p, q: at(run.policy, p, q), (0, None)), (None, 0)))(
        params, pp
    )
    he_idm = drive.scenario_env(sim, base_params, "continuous")
    idm_policy = IDMPolicy(he_idm.env)
    idm = jax.jit(
        jax.vmap(lambda p: rollouts(he_idm, idm_policy, k_dens, steps, episodes, params=p))
    )(params)
    return _metrics(he, learned), _metrics(he_idm, idm)


def main(argv=None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("out", help="OUT.json")
    ap.add_argument("specs", nargs="+", metavar="LABEL=RUN_DIR[:SEEDS]")
    ap.add_argument("--densities", type=float, nargs="+", default=list(DENSITIES))
    ap.add_argument("--episodes", type=int, default=EPISODES)
    ap.add_argument("--steps", type=int, default=STEPS)
    a = ap.parse_args(argv)
    densities = tuple(a.densities)
    runs = []
    for spec in a.specs:
        label, _, rest = spec.partition("=")
        path, _, n = rest.partition(":")
        runs.append((label, TrainedRun.load(path, "final"), int(n) if n else None))
    base_params = runs[0][1].env_params()
    result = {"densities": list(densities), "test_seed": TEST_SEED, "episodes": a.episodes,
              "steps": a.steps, "runs": {}}  # fmt: skip
    for label, run, n in runs:
        learned, idm = drive_at_densities(run, n, base_params, densities, a.episodes, a.steps)
        result["runs"][label] = {
            "path": str(run.path),
            "train_density": [run.config.env.density_min, run.config.env.density_max],
            "seeds": run.seeds[: learned[KEYS[0]].shape[0]],
            **{k: learned[k].mean(-1).tolist() for k in KEYS},  # (S, D)
        }
        result["idm"] = {k: idm[k].mean(-1).tolist() for k in KEYS}  # (D,), the same for all
    with open(a.out, "w") as f:
        json.dump(result, f, indent=1)
    for i, dens in enumerate(densities):
        print(f"\n{dens:g} vehicles / km / lane: " + ", ".join(KEYS) + " (per seed)")
        print(f"  {'IDM/MOBIL':24s} " + "  ".join(f"{result['idm'][k][i]:.3f}" for k in KEYS))
        for label, r in result["runs"].items():
            for s, seed in enumerate(r["seeds"]):
                vals = "  ".join(f"{r[k][s][i]:.3f}" for k in KEYS)
                print(f"  {label + ' seed ' + str(seed):24s} {vals}")
    return result


if __name__ == "__main__":
    main()
