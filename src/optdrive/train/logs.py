"""Run logs: CSV files (one row per episode and seed, per evaluation and seed) and
TensorBoard scalars. CSV rows are appended and flushed as they come; `truncate_csv`
rewrites a file (atomically) without the rows past a resumed checkpoint."""

from __future__ import annotations

import csv
import io
import itertools
import os
import time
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


_OPENED = itertools.count()  # TensorBoard writers opened by this process


class TensorBoard:
    """Scalars per seed (`seed3/return`) and their mean over seeds (`mean/return`).

    Written synchronously, one flush per call, with tensorboardX's `EventsWriter`:
    its `SummaryWriter` sends events through a `multiprocessing.Queue`, whose semaphores
    a sweep worker ended by Ctrl-C leaves behind ("leaked semaphore objects")."""

    def __init__(self, logdir: Path, purge_step: int | None = None):
        """purge_step: on resume, the first step whose earlier-written events TensorBoard
        discards (those logged after the checkpoint that is resumed)."""
        from tensorboardX.event_file_writer import EventsWriter
        from tensorboardX.proto.event_pb2 import Event, SessionLog

        self._event = Event
        Path(logdir).mkdir(parents=True, exist_ok=True)
        # the file is named by the second it was opened in: the pid keeps a resume in
        # another process within that second from overwriting it, and a per-process count
        # (zero-padded, so names sort in opening order) one in this process (a run resumed
        # through the Python API within a second truncated the killed run's events)
        suffix = f".{os.getpid()}.{next(_OPENED):04d}"
        self.w = EventsWriter(str(Path(logdir) / "events"), suffix)
        if purge_step is not None:
            start = SessionLog(status=SessionLog.START)
            self.w.write_event(Event(step=purge_step, wall_time=time.time(), session_log=start))
        self.w.flush()

    def scalars(self, prefix: str, values: dict, step: int) -> None:
        from tensorboardX.summary import scalar

        def add(tag, x):
            e = self._event(step=int(step), wall_time=time.time(), summary=scalar(tag, x))
            self.w.write_event(e)

        for k, v in values.items():
            v = np.asarray(v, np.float64)
            # NaN means 'none' (an actor loss of a DQN, a following distance without a
            # leader): left out, as TensorBoard would only warn about it
            if v.ndim == 0:
                if np.isfinite(v):
                    add(f"{prefix}/{k}", float(v))
                continue
            if not np.isfinite(v).any():
                continue
            add(f"{prefix}_mean/{k}", float(np.nanmean(v)))
            for i, x in enumerate(v):
                if np.isfinite(x):
                    add(f"{prefix}_seed{i}/{k}", float(x))
        self.w.flush()

    def close(self) -> None:
        self.w.close()
