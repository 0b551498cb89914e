"""A training run on disk: `runs/NAME/` with its config, logs, checkpoints and parameters.

  config.json           the TrainConfig (a resume must match it, episodes aside)
  episodes.csv          one row per episode and seed (training return, losses, ...)
  eval.csv              one row per evaluation and seed (E greedy episodes each)
  tb/                   TensorBoard scalars of both
  checkpoint.npz        the training state (optimisers, keys, ring pointers) of the last
                        checkpoint, replaced atomically: `--resume` continues from it
  replay/               the replay rows of that checkpoint, as segments of the rows added
                        between checkpoints (train/incremental.py)
  params/ep0000.npz     learner parameters of every seed at each evaluation (for selection)
  final.npz             learner parameters of every seed after the last episode
  summary.json          written at the end: wall-clock (also by phase: first episode with
                        its compilation, episodes, evaluations, checkpoints, saved
                        parameters, other), steps, last evaluation
Nothing of a run is overwritten by a new run: an existing run directory needs --resume.
"""

from __future__ import annotations

import json
import time
from pathlib import Path

import jax
import numpy as np

from optdrive.train import checkpoint, incremental
from optdrive.train.config import TrainConfig
from optdrive.train.incremental import Checkpointer
from optdrive.train.logs import EPISODE_FIELDS, EVAL_FIELDS, CsvLog, TensorBoard, truncate_csv
from optdrive.train.loop import Trainer, TrainState, make_train
from optdrive.train.progress import TrainProgress


def config_diff(a: dict, b: dict, prefix="", label="run") -> list[str]:
    """'field (label: a's value, given: b's value)' for every field where the dicts differ
    (nested dicts by dotted name; tuples and lists compare equal)."""
    out = []
    for k in sorted(set(a) | set(b)):
        va, vb = a.get(k), b.get(k)
        if isinstance(va, dict) and isinstance(vb, dict):
            out += config_diff(va, vb, f"{prefix}{k}.", label)
        elif (list(va) if isinstance(va, tuple) else va) != (
            list(vb) if isinstance(vb, tuple) else vb
        ):
            out.append(f"{prefix}{k} ({label}: {va!r}, given: {vb!r})")
    return out


def load_run_config(out: Path) -> TrainConfig:
    path = Path(out) / "config.json"
    if not path.exists():
        raise ValueError(f"{out}: no run here (config.json missing)")
    try:
        return TrainConfig.from_dict(json.loads(path.read_text()))
    except (json.JSONDecodeError, TypeError) as e:
        raise ValueError(f"{path}: unreadable ({e})") from None


def learner_params(ts: TrainState) -> dict:
    """The parameters that define the policies (and the critics) of all seeds."""
    ls = ts.seeds.learner
    return {"critic": ls.critic, "actor": ls.actor}


def _per_seed_rows(head: dict, values: dict, seeds: int) -> list[dict]:
    """One log row per seed: `head`, the seed index, and each value's entry (R,) for it."""
    return [head | {"seed": i} | {k: v[i] for k, v in values.items()} for i in range(seeds)]


class RunWriter:
    """Callbacks of `Trainer.__call__` that log, evaluate-save and checkpoint to `out`."""

    def __init__(
        self, trainer: Trainer, out: Path, start_episode: int, wall0: float, progress,
        checkpoint_meta: dict | None = None,
    ):  # fmt: skip
        self.trainer, self.out, self.c = trainer, Path(out), trainer.config
        # resumed: the next checkpoint appends to the replay segments of the one loaded
        self.checkpointer = Checkpointer(self.out, self.c.buffer_size, checkpoint_meta)
        (self.out / "params").mkdir(parents=True, exist_ok=True)
        self.episodes = CsvLog(self.out / "episodes.csv", EPISODE_FIELDS)
        self.evals = CsvLog(self.out / "eval.csv", EVAL_FIELDS)
        # resumed: TensorBoard drops what the killed process logged past the checkpoint
        # (its steps are env-steps; the checkpoint's own episode stays)
        purge = start_episode * self.c.episode_steps + 1 if start_episode else None
        self.tb = TensorBoard(self.out / "tb", purge_step=purge)
        self.wall = wall0  # training wall-clock (s) before this process
        # this process's wall-clock by phase (s): what a profile of the unit starts from
        self.phases = {"first_episode": 0.0, "episodes": 0.0, "evaluations": 0.0}
        self.phases |= {"checkpoints": 0.0, "eval_params": 0.0}
        self.first = True
        self.last_eval = None
        self.bar = TrainProgress(self.c, start_episode) if progress else None

    def __call__(self, kind, ts, m, n):
        c = self.c
        env_steps = n * c.episode_steps
        if kind == "episode":
            dt = float(m.pop("wall_s"))
            self.wall += dt
            self.phases["first_episode" if self.first else "episodes"] += dt
            self.first = False
            head = {"episode": n, "env_steps": env_steps, "wall_s": self.wall}
            self.episodes.write(_per_seed_rows(head, m, c.seeds))
            self.tb.scalars("train", m, env_steps)
            if self.bar is not None:
                self.bar.episode(m, n, dt)
            if n % c.checkpoint_every == 0 or n == c.episodes:
                t0 = time.perf_counter()
                self.save_checkpoint(ts)
                self.phases["checkpoints"] += time.perf_counter() - t0
        else:
            self.phases["evaluations"] += float(m.pop("wall_s"))
            ret = m["return"]  # (R, E)
            agg = {k: np.asarray(v, np.float64).mean(axis=1) for k, v in m.items()}
            agg["collisions"] = m["collisions"].sum(axis=1)
            agg["return_min"], agg["return_max"] = ret.min(axis=1), ret.max(axis=1)
            head = {"episode": n, "env_steps": env_steps, "train_wall_s": self.wall}
            self.evals.write(_per_seed_rows(head, agg, c.seeds))
            self.tb.scalars("eval", agg, env_steps)
            t0 = time.perf_counter()
            checkpoint.save(
                self.out / "params" / f"ep{n:04d}.npz", learner_params(ts), {"episode": n}
            )
            self.phases["eval_params"] += time.perf_counter() - t0
            self.last_eval = {k: float(np.mean(v)) for k, v in agg.items()}
            if self.bar is not None:
                self.bar.evaluation(self.last_eval["reward_mean"])

    def save_checkpoint(self, ts: TrainState) -> None:
        meta = {"episode": int(ts.episode), "wall_s": self.wall, "config": self.c.to_dict()}
        self.checkpointer.save(ts, meta)

    def close(self):
        self.episodes.close()
        self.evals.close()
        self.tb.close()
        if self.bar is not None:
            self.bar.close()


def finished_summary(out: Path, config: TrainConfig) -> dict | None:
    """The summary of the run in `out` if it has trained all of `config.episodes` (its
    summary.json and final.npz written at that episode), else None."""
    path = Path(out) / "summary.json"
    if not (path.exists() and (Path(out) / "final.npz").exists()):
        return None
    try:
        summary = json.loads(path.read_text())
    except json.JSONDecodeError:
        return None  # not a finished run's: training again rewrites it
    return summary if summary.get("episodes") == config.episodes else None


def train_run(config: TrainConfig, out: Path, resume: bool = False, progress: bool = True):
    """Train `config` into the run directory `out` (or continue it with resume=True).

    Every check happens before anything is written: a bad resume leaves the run as it was.
    Returns the summary dict (also written to summary.json); a resumed run that has
    finished all its episodes returns its summary at once (nothing is compiled or redone).
    """
    out = Path(out)
    has_run = (out / "config.json").exists()
    if has_run and not resume:
        raise ValueError(f"{out}: a run exists here; pass --resume to continue it")
    if resume and not has_run:
        raise ValueError(f"{out}: nothing to resume (no config.json)")
    if resume:
        diff = config_diff(load_run_config(out).protocol_dict(), config.protocol_dict())
        if diff:
            raise ValueError(f"{out}: config differs from the run's in " + "; ".join(diff))
        done = finished_summary(out, config)
        if done is not None:
            return done
    trainer = make_train(config)
    key = jax.random.PRNGKey(config.seed)
    state, start, wall0, meta = None, 0, 0.0, None
    if resume:
        if (out / incremental.CHECKPOINT).exists():
            state, meta = incremental.load(out, trainer.state_shape(key))
            start, wall0 = int(state.episode), float(meta.get("wall_s", 0.0))
            if start > config.episodes:
                raise ValueError(
                    f"{out}: the checkpoint is at episode {start}, past episodes={config.episodes}"
                )
        # logs past the checkpoint belong to episodes that will be redone; the evaluation
        # at the checkpoint's episode is redone too (the kill may have come before it)
        truncate_csv(out / "episodes.csv", EPISODE_FIELDS, start)
        truncate_csv(out / "eval.csv", EVAL_FIELDS, start - 1)
    out.mkdir(parents=True, exist_ok=True)
    checkpoint.atomic_write_text(out / "config.json", config.to_json())
    run = RunWriter(trainer, out, start, wall0, progress, meta)
    t0 = time.perf_counter()
    try:
        ts, _ = trainer(key, state, callback=run)
    finally:
        run.close()
    checkpoint.save(out / "final.npz", learner_params(ts), {"episode": int(ts.episode)})
    summary = {
        "setup": config.setup,
        "seeds": config.seeds,
        "episodes": int(ts.episode),
        "env_steps_per_seed": int(ts.env_steps),
        "grad_steps_per_seed": int(ts.grad_steps),
        "train_wall_s": run.wall,
        "process_wall_s": time.perf_counter() - t0,
        "phases_s": run.phases,
        "last_eval": run.last_eval,
    }
    summary["phases_s"]["other"] = summary["process_wall_s"] - sum(run.phases.values())
    checkpoint.atomic_write_text(out / "summary.json", json.dumps(summary, indent=2))
    return summary
