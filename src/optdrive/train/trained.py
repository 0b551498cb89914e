"""Trained policies out of a run directory: loading, the paper's selection rule, evaluation.

Selection (paper §5): among the evaluations after 2/3 of training, the (seed, evaluation)
with the highest average evaluation reward is the run's policy.
"""

from __future__ import annotations

import dataclasses
import functools
import math
from dataclasses import dataclass
from pathlib import Path

import jax
import numpy as np

from optdrive.agents.base import LearnerState
from optdrive.agents.greedy import GreedyPolicy
from optdrive.options.hierarchy import HierarchicalEnv
from optdrive.sim.config import EnvParams, at_density, fixed_density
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


@dataclass(frozen=True, eq=False)
class TrainedRun:
    """A trained run loaded for rollouts.

        run = TrainedRun.load("runs/hybrid", which="best")
        he, params = run.env("overtaking"), run.seed_params()
        traj = rollout(he, run.policy, key, 300, policy_params=params)

    params: the learner states of the loaded seeds (leaves with a leading axis S, in the
    order of `seeds`); policy: the learner's greedy master (its params: one seed's).
    """

    path: Path
    config: TrainConfig
    trainer: Trainer
    params: LearnerState
    seeds: list[int]

    @classmethod
    def load(cls, path, which: str = "final") -> TrainedRun:
        """The run in `path`: 'final' (every seed's final parameters), 'best' (the seed
        and evaluation the paper's selection rule picks) or an evaluated episode number."""
        path = Path(path)
        cfg = load_run_config(path)
        trainer = Trainer(cfg)
        file, seed = _params_file(path, which)
        if not file.exists() and which.isdigit():
            names = [f.stem[2:] for f in (path / "params").glob("ep*.npz")]
            have = sorted(int(n) for n in names if n.isdigit())
            raise ValueError(
                f"which={which!r}: no parameters of episode {int(which)} in {path}; it has "
                f"'final', 'best' and the evaluated episodes {have or 'none'}"
            )
        if not file.exists():
            raise ValueError(f"{file}: missing (is the run finished / was that episode evaluated?)")
        template = trainer.state_shape(jax.random.PRNGKey(cfg.seed)).seeds.learner
        p, _ = checkpoint.load(file, {"critic": template.critic, "actor": template.actor})
        ls = LearnerState(p["critic"], p["critic"], {}, p["actor"], p["actor"], {})
        seeds = list(range(cfg.seeds))
        if seed is not None:
            ls = jax.tree_util.tree_map(lambda x: x[seed : seed + 1], ls)
            seeds = [seed]
        return cls(path, cfg, trainer, ls, seeds)

    @property
    def learner(self):
        return self.trainer.learner

    @property
    def policy(self) -> GreedyPolicy:
        return GreedyPolicy(self.trainer.learner)

    @functools.cached_property
    def _greedy(self):
        return jax.jit(self.learner.greedy)

    def gym_action(self, obs, action_mask=None, i: int = 0):
        """The greedy action of the i-th loaded seed for a Gymnasium observation, in the
        Gymnasium env's action format (`optdrive.gym.action_space`): an array (2,) in the
        continuous mode, an int for options / combined, (array (1,), int) for hybrid.
        action_mask: info["action_mask"] (required outside the continuous mode)."""
        mode = self.learner.mode
        if action_mask is None:
            if mode.discrete:
                raise ValueError(f"action_mask: required in mode {mode.name!r}")
            action_mask = np.ones(1, bool)
        mask = np.asarray(action_mask, bool)
        if mask.shape != (mode.n_choices,):
            raise ValueError(
                f"action_mask: shape {mask.shape}, mode {mode.name!r} has {mode.n_choices}"
            )
        a_cont, a_disc = self._greedy(self.seed_params(i), np.asarray(obs, np.float32), mask)
        a_cont = np.asarray(a_cont, np.float32)
        if not mode.discrete:
            return a_cont
        return int(a_disc) if mode.cont_dim == 0 else (a_cont, int(a_disc))

    def seed_params(self, i: int = 0) -> LearnerState:
        """The parameters of the i-th loaded seed (leaves without the seed axis)."""
        if not 0 <= i < len(self.seeds):
            raise ValueError(f"i={i}: this run has {len(self.seeds)} loaded seed(s)")
        return jax.tree_util.tree_map(lambda x: x[i], self.params)

    def only(self, i: int) -> TrainedRun:
        """This run with the i-th loaded seed only."""
        self.seed_params(i)  # checks i
        params = jax.tree_util.tree_map(lambda x: x[i : i + 1], self.params)
        return dataclasses.replace(self, params=params, seeds=[self.seeds[i]])

    def env_params(self, density: float | None = None) -> EnvParams:
        """The training EnvParams, at a fixed `density` (vehicles / km / lane) if given."""
        params = self.trainer.env_params()
        return params if density is None else fixed_density(params, density)

    def env(self, scenario: str = "random", density: float | None = None) -> HierarchicalEnv:
        """The run's road and mode on `scenario`, its arrays sized for `density` (the
        training vehicle count where that is more)."""
        sim, params = self.config.sim, self.env_params()
        if density is not None:
            sim, params = at_density(sim, params, density)
        sim = dataclasses.replace(sim, scenario=scenario)
        return HierarchicalEnv(Env(sim, params), self.config.setup)

    def evaluate(
        self,
        scenario: str = "random",
        density: float | None = None,
        episodes: int = 10,
        steps: int | None = None,
        policy: str | tuple[str, ...] = "greedy",
        seed: int = 0,
        compiler_options: dict | None = None,
    ) -> dict:
        """Metrics (S, E) of E episodes per loaded seed (the same episodes for all); with
        a tuple of policies (S, P, E), all of them in one compiled program, compiled with
        XLA's `compiler_options` (None: its defaults)."""
        he = self.env(scenario, density)
        ev = make_evaluator(he, self.learner, steps or self.config.eval_len, episodes)
        params = he.default_params
        fn = jax.jit(
            jax.vmap(lambda s, k: ev(s, k, policy, params), (0, None)),
            compiler_options=compiler_options,
        )
        return jax.tree_util.tree_map(np.asarray, fn(self.params, jax.random.PRNGKey(seed)))


__all__ = ["TrainedRun", "select_best"]
