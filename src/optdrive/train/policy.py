"""Trained policies out of a run directory: loading, the paper's selection rule, evaluation.

Selection (paper §5): among the evaluations after 2/3 of training, the (seed, evaluation)
with the highest average evaluation reward is the run's policy.
"""

from __future__ import annotations

import math
from pathlib import Path

import jax
import numpy as np

from optdrive.agents.base import LearnerState
from optdrive.options.hierarchy import HierarchicalEnv
from optdrive.sim.config import SimConfig
from optdrive.sim.env import Env
from optdrive.train import checkpoint
from optdrive.train.config import TrainConfig
from optdrive.train.evaluate import make_evaluator
from optdrive.train.logs import read_csv
from optdrive.train.loop import Trainer
from optdrive.train.run import load_run_config


def select_best(eval_rows: list[dict], episodes: int, frac: float = 2 / 3, key="reward_mean"):
    """(seed, episode, value) of the best evaluation at or after frac * episodes.

    eval_rows: dicts with 'seed', 'episode' and `key` (one per seed and evaluation).
    """
    start = math.ceil(frac * episodes - 1e-9)
    cands = [r for r in eval_rows if r["episode"] >= start and np.isfinite(r[key])]
    if not cands:
        raise ValueError(f"no evaluation at or after episode {start} of {episodes} to select from")
    best = max(cands, key=lambda r: (r[key], -r["seed"], -r["episode"]))
    return int(best["seed"]), int(best["episode"]), float(best[key])


def _params_file(out: Path, which: str) -> tuple[Path, int | None]:
    """(file, seed or None for all) of `which`: 'final', 'best' or an episode number."""
    if which == "final":
        return out / "final.npz", None
    if which == "best":
        cfg = load_run_config(out)
        seed, ep, _ = select_best(read_csv(out / "eval.csv"), cfg.episodes)
        return out / "params" / f"ep{ep:04d}.npz", seed
    if which.isdigit():
        return out / "params" / f"ep{int(which):04d}.npz", None
    raise ValueError(f"which={which!r}: 'final', 'best' or an evaluated episode number")


def load_policy(out: Path, which: str = "final"):
    """(config, trainer, learner states with a leading seed axis, seed indices) of a run."""
    out = Path(out)
    cfg = load_run_config(out)
    trainer = Trainer(cfg)
    path, seed = _params_file(out, which)
    if not path.exists():
        raise ValueError(f"{path}: missing (is the run finished / was that episode evaluated?)")
    key = jax.random.PRNGKey(cfg.seed)
    template = trainer.state_shape(key).seeds.learner
    params, _ = checkpoint.load(path, {"critic": template.critic, "actor": template.actor})
    ls = LearnerState(params["critic"], params["critic"], {}, params["actor"], params["actor"], {})
    seeds = list(range(cfg.seeds))
    if seed is not None:
        ls = jax.tree_util.tree_map(lambda x: x[seed : seed + 1], ls)
        seeds = [seed]
    return cfg, trainer, ls, seeds


def evaluate_policy(
    cfg: TrainConfig,
    trainer: Trainer,
    ls,
    scenario: str = "random",
    density: float | None = None,
    episodes: int = 10,
    steps: int | None = None,
    policy: str = "greedy",
    seed: int = 0,
):
    """Metrics (S, E) of E episodes per loaded seed on `scenario` at a fixed density."""
    sim = SimConfig(n_vehicles=cfg.n_vehicles, road=cfg.road, scenario=scenario)
    params = trainer.env_params()
    if density is not None:
        params = params.replace(density_min=density, density_max=density)
    he = HierarchicalEnv(Env(sim, params), cfg.setup)
    steps = steps or cfg.eval_len
    ev = make_evaluator(he, trainer.learner, steps, episodes)
    fn = jax.jit(jax.vmap(lambda s, k: ev(s, k, policy), (0, None)))
    m = fn(ls, jax.random.PRNGKey(seed))
    return jax.tree_util.tree_map(np.asarray, m)


__all__ = ["evaluate_policy", "load_policy", "select_best"]
