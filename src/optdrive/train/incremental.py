"""Training checkpoints that write only the replay rows added since the last checkpoint.

A paper-budget unit holds five 1e6-row replay buffers (2.8 GB); writing all of them at
every checkpoint took 9 % of the unit's wall-clock, while between two checkpoints only
checkpoint_every x T rows per seed change (5 % of a full buffer). So a run directory keeps

  checkpoint.npz            the training state without the replay rows (learners,
                            optimisers, keys, ring pointers) and, in its meta, the list of
                            replay segments that rebuild the rows
  replay/<lo>-<hi>.npz      the rows of global transitions [lo, hi) of every seed (R, n, ...)

Every seed adds T rows per episode in lockstep, so global transition g (counted from 0
over the run) sits at ring slot g mod capacity and the run has written env_steps rows.
A save writes the segment [last saved, env_steps) (at most the last `capacity` rows),
then checkpoint.npz (atomically, naming the live segments), then deletes segments no
live row needs; a kill at any point leaves the previous checkpoint loadable. Loading
writes the segments in order into zero buffers (a fresh buffer is zeros), so the state
is the saved one bit for bit. checkpoint.npz files of older optdrive versions (the whole
state in one file) load as they are.
"""

from __future__ import annotations

from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from optdrive.train import checkpoint
from optdrive.train.checkpoint import CheckpointError

CHECKPOINT, REPLAY_DIR = "checkpoint.npz", "replay"


def _split(ts):
    """(ts without its replay rows, the rows: dict of (R, capacity, ...) leaves)."""
    buf = ts.seeds.buffer
    return ts.replace(seeds=ts.seeds.replace(buffer=buf.replace(data=None))), buf.data


def _join(small, data):
    buf = small.seeds.buffer
    return small.replace(seeds=small.seeds.replace(buffer=buf.replace(data=data)))


def _slots(lo: int, hi: int, capacity: int) -> np.ndarray:
    return np.arange(lo, hi, dtype=np.int64) % capacity


class Checkpointer:
    """Saves a run's TrainState into `out` incrementally (see the module docstring).

    capacity: the replay buffer's rows per seed. Resuming, pass the meta that `load`
    returned, so the next save appends to the segments of that checkpoint."""

    def __init__(self, out: Path, capacity: int, meta: dict | None = None):
        self.out, self.capacity = Path(out), int(capacity)
        replay = (meta or {}).get("replay")
        self.segments = list(replay["segments"]) if replay else []
        self.saved = self.segments[-1]["hi"] if self.segments else 0

    def save(self, ts, meta: dict) -> None:
        small, data = _split(ts)
        g = int(ts.env_steps)
        lo = max(self.saved, g - self.capacity)
        if lo < g:
            slots = jnp.asarray(_slots(lo, g, self.capacity))
            rows = jax.tree_util.tree_map(lambda d: jnp.take(d, slots, axis=1), data)
            name = f"{REPLAY_DIR}/{lo:012d}-{g:012d}.npz"
            (self.out / REPLAY_DIR).mkdir(parents=True, exist_ok=True)
            checkpoint.save(self.out / name, rows, {"lo": lo, "hi": g})
            self.segments.append({"file": name, "lo": lo, "hi": g})
        # a segment is live while it holds a row of the last `capacity` transitions
        self.segments = [s for s in self.segments if s["hi"] > g - self.capacity]
        self.saved = g
        replay = {"capacity": self.capacity, "segments": self.segments}
        checkpoint.save(self.out / CHECKPOINT, small, meta | {"replay": replay})
        live = {s["file"] for s in self.segments}
        for f in (self.out / REPLAY_DIR).glob("*.npz"):
            if f"{REPLAY_DIR}/{f.name}" not in live:
                f.unlink()


def load(out: Path, template):
    """(TrainState shaped like `template` (may be abstract), meta) of the checkpoint in the
    run directory `out`. Raises CheckpointError (a ValueError) naming the file at fault."""
    out = Path(out)
    path = out / CHECKPOINT
    meta = checkpoint.read_meta(path)
    if "replay" not in meta:  # written whole, by optdrive before incremental checkpoints
        return checkpoint.load(path, template)
    small_t, data_t = _split(template)
    small, meta = checkpoint.load(path, small_t)
    replay, g = meta["replay"], int(small.env_steps)
    capacity = int(replay["capacity"])
    if capacity != jax.tree_util.tree_leaves(data_t)[0].shape[1]:
        raise CheckpointError(f"{path}: replay capacity {capacity} is not this run's")
    segs = replay["segments"]
    want_lo = max(0, g - capacity)
    covered = segs and segs[0]["lo"] <= want_lo and segs[-1]["hi"] == g
    gaps = any(a["hi"] != b["lo"] for a, b in zip(segs, segs[1:], strict=False))
    if (g > 0 and not covered) or gaps:
        raise CheckpointError(f"{path}: its replay segments do not cover rows [{want_lo}, {g})")
    data = jax.tree_util.tree_map(lambda t: np.zeros(t.shape, t.dtype), data_t)
    for s in segs:
        n = s["hi"] - s["lo"]
        rows_t = jax.tree_util.tree_map(
            lambda t, n=n: jax.ShapeDtypeStruct((t.shape[0], n, *t.shape[2:]), t.dtype), data_t
        )
        if not (out / s["file"]).exists():
            raise CheckpointError(f"{out / s['file']}: replay segment missing")
        rows, _ = checkpoint.load(out / s["file"], rows_t)
        slots = _slots(s["lo"], s["hi"], capacity)

        def put(d, r, slots=slots):
            d[:, slots] = np.asarray(r)

        jax.tree_util.tree_map(put, data, rows)
    return _join(small, jax.tree_util.tree_map(jnp.asarray, data)), meta


__all__ = ["CHECKPOINT", "REPLAY_DIR", "Checkpointer", "load"]
