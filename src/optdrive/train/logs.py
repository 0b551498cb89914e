"""Run logs: CSV files (one row per episode and seed, per evaluation and seed) and
TensorBoard scalars. CSV rows are appended and flushed as they come; `truncate_csv`
rewrites a file (atomically) without the rows past a resumed checkpoint."""

from __future__ import annotations

import csv
import io
from pathlib import Path

import numpy as np

from optdrive.train.checkpoint import atomic_write_text

EPISODE_FIELDS = (
    "episode", "seed", "env_steps", "wall_s", "return", "reward_mean", "collisions",
    "speed_mean", "critic_loss", "q_mean", "actor_loss",
    "lc_started_explore", "lc_started_greedy", "lc_completed",
)  # fmt: skip
EVAL_FIELDS = (
    "episode", "seed", "env_steps", "train_wall_s", "return", "return_min", "return_max",
    "reward_mean", "collisions", "steps", "speed_mean", "right_lane_share", "centre_offset",
    "lane_changes",
)  # fmt: skip


class CsvLog:
    def __init__(self, path: Path, fields: tuple[str, ...]):
        self.path, self.fields = Path(path), fields
        new = not self.path.exists() or self.path.stat().st_size == 0
        self._f = open(self.path, "a", newline="")
        self._w = csv.DictWriter(self._f, fieldnames=fields)
        if new:
            self._w.writeheader()

    def write(self, rows: list[dict]) -> None:
        for r in rows:
            self._w.writerow({k: _fmt(r.get(k)) for k in self.fields})
        self._f.flush()

    def close(self) -> None:
        self._f.close()


def _fmt(v):
    if v is None:
        return ""
    v = v.item() if isinstance(v, np.generic | np.ndarray) else v
    return f"{v:.6g}" if isinstance(v, float) else v


def read_csv(path: Path) -> list[dict]:
    """Rows of a log as dicts of floats (empty cells: NaN); partial last lines dropped."""
    path = Path(path)
    if not path.exists():
        return []
    text = path.read_text()
    if text and not text.endswith("\n"):
        text = text[: text.rfind("\n") + 1]  # a line cut by a kill
    rows = []
    for r in csv.DictReader(io.StringIO(text)):
        try:
            rows.append({k: float(v) if v != "" else float("nan") for k, v in r.items()})
        except (TypeError, ValueError):
            continue
    return rows


def truncate_csv(path: Path, fields: tuple[str, ...], last_episode: int) -> None:
    """Keep the rows with episode <= last_episode (and the header)."""
    path = Path(path)
    if not path.exists():
        return
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=fields)
    w.writeheader()
    for r in read_csv(path):
        if r["episode"] <= last_episode:
            w.writerow({k: _fmt(_int_if_whole(r.get(k))) for k in fields})
    atomic_write_text(path, buf.getvalue())


def _int_if_whole(v):
    if isinstance(v, float) and np.isfinite(v) and v == int(v):
        return int(v)
    return v


class TensorBoard:
    """Scalars per seed (`seed3/return`) and their mean over seeds (`mean/return`)."""

    def __init__(self, logdir: Path, purge_step: int | None = None):
        from tensorboardX import SummaryWriter

        self.w = SummaryWriter(str(logdir), purge_step=purge_step)

    def scalars(self, prefix: str, values: dict, step: int) -> None:
        for k, v in values.items():
            v = np.asarray(v, np.float64)
            # NaN means 'none' (an actor loss of a DQN, a following distance without a
            # leader): left out, as TensorBoard would only warn about it
            if v.ndim == 0:
                if np.isfinite(v):
                    self.w.add_scalar(f"{prefix}/{k}", float(v), step)
                continue
            if not np.isfinite(v).any():
                continue
            self.w.add_scalar(f"{prefix}_mean/{k}", float(np.nanmean(v)), step)
            for i, x in enumerate(v):
                if np.isfinite(x):
                    self.w.add_scalar(f"{prefix}_seed{i}/{k}", float(x), step)

    def close(self) -> None:
        self.w.close()
