"""`optdrive bench checkpoint`: what a training checkpoint costs, whole against incremental.

The state is a real TrainState of the setup (`Trainer.init`: R seeds, replay buffers of
`buffer_size` rows) late in a run, checkpointed three times `interval` rows per seed
apart (one checkpoint period): the third save is the steady state of a long run.
Whole: `train.checkpoint.save` of the entire state (how optdrive checkpointed before
train/incremental.py); incremental: `train.incremental.Checkpointer`. Both write to
`--dir` (default: a temporary folder) with an fsync, and both are loaded back. The paper
budget's period is checkpoint_every x T = 10 x 5000 = 5e4 rows per seed.
"""

from __future__ import annotations

import json
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

from optdrive.options.modes import MODES


@dataclass
class CheckpointBench:
    """Time and size of a training checkpoint, whole state against replay segments."""

    setup: Literal[tuple(MODES)] = "hybrid"
    """Setup whose TrainState is saved (its transition rows differ in width)."""
    seeds: int = 5
    """Seeds R in the state (a paper-budget unit has 5)."""
    buffer_size: int = 1_000_000
    """Replay capacity per seed."""
    interval: int = 50_000
    """Rows per seed added between two checkpoints (checkpoint_every x T)."""
    vehicles: int = 50
    """Vehicle array size N (sets the observation width)."""
    dir: str = ""
    """Folder to write in ('' : a temporary folder, removed afterwards)."""
    json: bool = False
    """Print one JSON object instead of the table."""

    def __post_init__(self):
        for name in ("seeds", "buffer_size", "interval", "vehicles"):
            if getattr(self, name) < 1:
                raise ValueError(f"{name}={getattr(self, name)}: must be >= 1")
        if self.interval > self.buffer_size:
            raise ValueError(f"interval={self.interval}: exceeds buffer_size={self.buffer_size}")


def _size(paths) -> int:
    return sum(p.stat().st_size for p in paths if p.is_file())


def _bench(cmd: CheckpointBench, folder: Path) -> dict:
    import jax

    from optdrive.sim.config import SimConfig
    from optdrive.train import TrainConfig, checkpoint, incremental, make_train

    cfg = TrainConfig(
        setup=cmd.setup,
        seeds=cmd.seeds,
        episode_steps=cmd.interval,
        warmup_steps=cmd.interval,
        buffer_size=cmd.buffer_size,
        sim=SimConfig(n_vehicles=cmd.vehicles),
    )
    trainer = make_train(cfg)
    key = jax.random.PRNGKey(0)
    ts = trainer.init(key)
    template = trainer.state_shape(key)
    late = 3 * cmd.buffer_size  # transitions written so far: the ring has wrapped
    whole_dir, inc_dir = folder / "whole", folder / "incremental"
    whole_dir.mkdir(), inc_dir.mkdir()
    ck = incremental.Checkpointer(inc_dir, cmd.buffer_size)
    out = {}
    # the first save writes the whole ring (as the first after a resume does), the second
    # compiles the gather of `interval` rows, the third is what every later one costs
    saves = ("first", "second", "steady")
    for i, step in enumerate(saves):
        steps = jax.numpy.asarray(late - (2 - i) * cmd.interval, ts.env_steps.dtype)
        state = ts.replace(env_steps=steps)
        t0 = time.perf_counter()
        ck.save(state, {"episode": 0})
        out[f"incremental_{step}_save_s"] = time.perf_counter() - t0
    out["incremental_written_bytes"] = _size(
        [inc_dir / incremental.CHECKPOINT, inc_dir / ck.segments[-1]["file"]]
    )
    out["incremental_on_disk_bytes"] = _size(inc_dir.rglob("*"))
    t0 = time.perf_counter()
    back, _ = incremental.load(inc_dir, template)
    jax.block_until_ready(back)
    out["incremental_load_s"] = time.perf_counter() - t0
    del back
    t0 = time.perf_counter()
    checkpoint.save(whole_dir / incremental.CHECKPOINT, state, {"episode": 0})
    out["whole_save_s"] = time.perf_counter() - t0
    out["whole_bytes"] = _size(whole_dir.rglob("*"))
    t0 = time.perf_counter()
    back, _ = incremental.load(whole_dir, template)
    jax.block_until_ready(back)
    out["whole_load_s"] = time.perf_counter() - t0
    out["save_speedup"] = out["whole_save_s"] / out["incremental_steady_save_s"]
    return out


def run_checkpoint_bench(cmd: CheckpointBench) -> dict:
    if cmd.dir:
        folder = Path(cmd.dir)
        folder.mkdir(parents=True, exist_ok=True)
        with tempfile.TemporaryDirectory(dir=folder) as d:
            res = _bench(cmd, Path(d))
    else:
        with tempfile.TemporaryDirectory() as d:
            res = _bench(cmd, Path(d))
    report = {
        "bench": "checkpoint",
        "setup": cmd.setup,
        "seeds": cmd.seeds,
        "buffer_size": cmd.buffer_size,
        "interval": cmd.interval,
        **res,
    }
    if cmd.json:
        print(json.dumps(report))
    else:
        mb = 1e6
        print(
            f"checkpoint of {cmd.setup}, {cmd.seeds} seeds x {cmd.buffer_size:,} rows, "
            f"{cmd.interval:,} new rows per seed per checkpoint"
        )
        print(f"{'':12} {'save (s)':>9} {'written (MB)':>13} {'on disk (MB)':>13} {'load (s)':>9}")
        print(
            f"{'whole':12} {res['whole_save_s']:9.2f} {res['whole_bytes'] / mb:13.1f} "
            f"{res['whole_bytes'] / mb:13.1f} {res['whole_load_s']:9.2f}"
        )
        print(
            f"{'incremental':12} {res['incremental_steady_save_s']:9.2f} "
            f"{res['incremental_written_bytes'] / mb:13.1f} "
            f"{res['incremental_on_disk_bytes'] / mb:13.1f} {res['incremental_load_s']:9.2f}"
        )
        print(f"save: {res['save_speedup']:.1f}x faster incrementally (steady state)")
    return report
