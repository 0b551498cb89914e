"""Trained drivers shipped with the package: one selected policy per setup.

    run = optdrive.load_pretrained("hybrid")          # a `TrainedRun` of one seed
    traj = rollout(run.env("overtaking"), run.policy, key, 400,
                   policy_params=run.seed_params())
    action = run.gym_action(obs, info["action_mask"])  # in a Gymnasium loop

Each shipped policy is a run directory of one seed under `optdrive/pretrained/<setup>/`:
  config.json   the TrainConfig it was trained with (seeds = 1, first_seed = its seed)
  final.npz     its learner parameters (critic and actor: a few thousand weights)
  meta.json     where it came from (sweep, budget, commit, selected seed and episode) and
                the scores recorded with these parameters when exported (`SCORE_PROTOCOL`),
                which the tests check the loaded policy still reaches.
`experiments.pretrained.export_sweep` writes them from a finished reproduction.
"""

from __future__ import annotations

import json
from pathlib import Path

import jax
import numpy as np

from optdrive.runtime.files import atomic_write_text
from optdrive.train import checkpoint
from optdrive.train.trained import TrainedRun

PRETRAINED_DIR = Path(__file__).resolve().parent.parent / "pretrained"
"""Where the shipped policies live inside the package."""

SCORE_PROTOCOL = {
    "overtaking": {"scenario": "overtaking", "episodes": 2, "steps": 400, "seed": 0},
    "training_traffic": {"scenario": "random", "episodes": 4, "steps": 1000, "seed": 0},
}
"""The evaluations whose scores meta.json records (mean reward per step, collisions)."""


def available(root: Path | None = None) -> list[str]:
    """The setups with a shipped policy in `root` (default: PRETRAINED_DIR)."""
    root = PRETRAINED_DIR if root is None else Path(root)
    if not root.is_dir():
        return []
    return sorted(p.name for p in root.iterdir() if (p / "meta.json").exists())


def load_pretrained(name: str, root: Path | None = None) -> TrainedRun:
    """The shipped policy of setup `name` (in `root`, default PRETRAINED_DIR) as a
    one-seed `TrainedRun`; a ValueError names the shipped ones otherwise."""
    root = PRETRAINED_DIR if root is None else Path(root)
    have = available(root)
    if name not in have:
        raise ValueError(f"pretrained={name!r}: shipped policies are {have or 'none'}")
    return TrainedRun.load(root / name, "final")


def meta(name: str, root: Path | None = None) -> dict:
    """meta.json of the shipped policy `name`."""
    root = PRETRAINED_DIR if root is None else Path(root)
    if name not in available(root):
        load_pretrained(name, root)  # raises, naming the shipped ones
    return json.loads((root / name / "meta.json").read_text())


def record_scores(run: TrainedRun) -> dict:
    """The scores of `SCORE_PROTOCOL` for a one-seed run: {name: {reward_mean,
    collisions}}."""
    out = {}
    for name, p in SCORE_PROTOCOL.items():
        m = run.evaluate(p["scenario"], None, p["episodes"], p["steps"], "greedy", p["seed"])
        out[name] = {
            "reward_mean": float(np.mean(m["reward_mean"])),
            "collisions": int(np.sum(m["collisions"])),
        }
    return out


def export(run: TrainedRun, seed_index: int, dest: Path, source: dict) -> dict:
    """Write seed `seed_index` of `run` as a shipped policy in `dest` (a folder); `source`
    (JSON-able) says where it came from. Returns the meta written."""
    one = run.only(seed_index)
    seed = one.config.first_seed + one.seeds[0]
    cfg = one.config.replace(seeds=1, first_seed=seed)
    dest = Path(dest)
    dest.mkdir(parents=True, exist_ok=True)
    atomic_write_text(dest / "config.json", json.dumps(cfg.to_dict(), indent=2))
    params = {"critic": one.params.critic, "actor": one.params.actor}
    checkpoint.save(dest / "final.npz", jax.device_get(params), {"seed": seed})
    shipped = TrainedRun.load(dest, "final")
    info = {"setup": cfg.setup, "seed": seed, "source": source}
    info["scores"] = record_scores(shipped)
    atomic_write_text(dest / "meta.json", json.dumps(info, indent=2))
    return info


__all__ = ["PRETRAINED_DIR", "available", "export", "load_pretrained", "meta", "record_scores"]
