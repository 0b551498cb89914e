"""What a running sweep is doing, read off the run folder: the parent tails each training
unit's episodes.csv and eval.csv (the workers append and flush a row per episode), so it
needs no channel to the workers and works the same for local and Ray workers.

  queued      not started by a worker yet (no run directory; a test unit: no start marker
              written since this invocation began)
  compiling   started; no episode yet (the first compile takes 20-40 s)
  training    episodes done of the budget, seed-steps/s, last evaluation score, ETA (the
              speed of the last 10 episodes: the first one compiles; once the parent
              has watched a unit for an evaluation period, the ETA is its wall-clock
              pace, evaluations and checkpoints included: WallPace)
  testing     a test unit: its phase (overtaking, densities, gif, random master) and the
              episodes of the phases done of its total (units/<unit>.progress)

On a terminal: one live tqdm bar per running unit under a bar of the units done, which
says when training ends, then (training done) what is being tested. Elsewhere (a log
file, CI): a plain line per unit when it starts or changes phase, and every `every_s` as
it trains.
"""

from __future__ import annotations

import sys
import time
from dataclasses import dataclass, replace
from pathlib import Path

from optdrive.experiments.config import Sweep, Unit
from optdrive.experiments.units import progress_file, run_dir, started_marker

PACE_EPISODES = 10  # speed and ETA from this many recent episodes


@dataclass
class Status:
    state: str  # queued | compiling | training | testing
    episodes: int = 0
    total: int = 0
    seed_steps_per_s: float | None = None
    eval_score: float | None = None
    eta_s: float | None = None  # of this unit's training
    phase: str = ""  # of a test unit

    def key(self) -> tuple[str, str]:
        """What a plain-line view prints again on change."""
        return self.state, self.phase

    def rates(self) -> str:
        """Speed, last evaluation and ETA (what a bar shows beside its episode count)."""
        parts = []
        if self.seed_steps_per_s:
            parts.append(f"{self.seed_steps_per_s:,.0f} seed-steps/s")
        if self.eval_score is not None:
            parts.append(f"eval {self.eval_score:.3f}")
        if self.eta_s is not None:
            parts.append(f"ETA {duration(self.eta_s)}")
        return ", ".join(parts)

    def text(self) -> str:
        if self.state == "testing" and self.phase:
            return f"testing: {self.phase}, {self.episodes}/{self.total} episodes"
        if self.state != "training":
            return self.state
        return ", ".join(p for p in (f"{self.episodes}/{self.total} episodes", self.rates()) if p)


def duration(s: float) -> str:
    s = max(float(s), 0.0)
    if s < 90:
        return f"{s:.0f} s"
    if s < 5400:
        return f"{s / 60:.0f} min"
    return f"{s / 3600:.1f} h"


def unit_status(out: Path, sw: Sweep, unit: Unit, since: float = 0.0) -> Status:
    """The status of a submitted, unfinished unit (`since`: when this invocation began, as
    time.time(); an older start marker is a killed invocation's)."""
    from optdrive.train.logs import read_csv

    if unit.kind != "train":
        m = started_marker(out, unit)
        if not (m.exists() and m.stat().st_mtime >= since):
            return Status("queued")
        return _test_status(progress_file(out, unit), since)
    d = run_dir(out, unit.setup, unit.group)
    total = sw.train.episodes
    if not (d / "config.json").exists():
        return Status("queued", total=total)
    rows = read_csv(d / "episodes.csv")
    if not rows:
        return Status("compiling", total=total)
    last = max(int(r["episode"]) for r in rows)

    def at(e):  # (training wall-clock, env steps) per seed after episode e
        r = next(r for r in rows if int(r["episode"]) == e)
        return float(r["wall_s"]), float(r["env_steps"])

    # the pace of the last PACE_EPISODES episodes: not the first, which compiles (with one
    # episode logged there is no pace yet)
    first = max(min(int(r["episode"]) for r in rows), last - PACE_EPISODES)
    (w0, s0), (w1, s1) = at(first), at(last)
    wall, steps, n = w1 - w0, s1 - s0, last - first
    seeds = len(sw.group_seeds(unit.group))
    evals = read_csv(d / "eval.csv")
    score = None
    if evals:
        e = max(int(r["episode"]) for r in evals)
        vals = [float(r["reward_mean"]) for r in evals if int(r["episode"]) == e]
        score = sum(vals) / len(vals)
    per_episode = wall / n if wall > 0 else None
    return Status(
        "training",
        episodes=last,
        total=total,
        seed_steps_per_s=seeds * steps / wall if wall > 0 else None,
        eval_score=score,
        eta_s=per_episode * (total - last) if per_episode else None,
    )


def _test_status(path: Path, since: float) -> Status:
    """A started test unit's phase and episodes, from its progress file (a killed
    invocation's, older than `since`, does not count)."""
    import json

    try:
        if path.stat().st_mtime < since:
            return Status("testing")
        doc = json.loads(path.read_text())
    except (OSError, ValueError):  # not written yet
        return Status("testing")
    return Status("testing", int(doc["done"]), int(doc["total"]), phase=str(doc["phase"]))


def training_eta(statuses: dict[str, Status], queued_train: int, total: int, workers: int):
    """Seconds until all training ends, if the running units' pace holds: the episodes left
    (running and queued units) at their mean time per episode, over the workers."""
    paces = [
        s.eta_s / (s.total - s.episodes)
        for s in statuses.values()
        if s.eta_s and s.total > s.episodes
    ]
    if not paces:
        return None
    left = sum(s.total - s.episodes for s in statuses.values() if s.state != "testing")
    left += queued_train * total
    return left * (sum(paces) / len(paces)) / max(1, workers)


class WallPace:
    """Each training unit's pace as the parent sees it: wall-clock seconds per episode over
    at least PACE_EPISODES episodes and one evaluation and checkpoint period, so that both
    fall inside. The episodes.csv pace counts the episode programs alone; at the paper
    budget evaluations and checkpoints are a sixth of a unit (docs/results/README.md, `paper/`)."""

    def __init__(self, sw: Sweep):
        c = sw.train
        self.span = max(PACE_EPISODES, c.eval_every, c.checkpoint_every)
        self.seen: dict[str, list[tuple[float, int]]] = {}  # name -> (time, episodes) first seen

    def observe(self, name: str, status: Status, now: float) -> Status:
        """`status` with its ETA from the wall-clock pace, once `span` episodes were watched
        (until then the episodes.csv ETA). `now`: time.monotonic() of this poll."""
        if status.state != "training":
            return status
        h = self.seen.setdefault(name, [])
        if not h or status.episodes > h[-1][1]:
            h.append((now, status.episodes))
        back = [i for i, (_, e) in enumerate(h) if e <= status.episodes - self.span]
        if not back:
            return status
        del h[: back[-1]]  # keep the latest observation far enough back, and what follows
        (t0, e0), (t1, e1) = h[0], h[-1]
        per_episode = (t1 - t0) / (e1 - e0)
        return replace(status, eta_s=per_episode * (status.total - status.episodes))


class Display:
    """The live view of a sweep (see the module docstring); `echo` prints other lines."""

    def __init__(self, n_units: int, n_done: int, echo=print, stream=None, every_s=60.0):
        self.stream = sys.stdout if stream is None else stream
        self.live = hasattr(self.stream, "isatty") and self.stream.isatty()
        self.echo, self.every_s = echo, every_s
        self.n_done = n_done
        self.bars, self.said = {}, {}  # unit name -> tqdm bar / (key, time) last printed
        self.positions: dict[str, int] = {}  # unit name -> its bar's line
        self.top = None
        if self.live:
            from tqdm import tqdm

            self._tqdm = tqdm
            self.top = tqdm(total=n_units, initial=n_done, desc="units", file=self.stream,
                            position=0, dynamic_ncols=True)  # fmt: skip

    def say(self, line: str) -> None:
        if self.live:
            with self._tqdm.external_write_mode(file=self.stream):
                self.echo(line)
        else:
            self.echo(line)

    def update(
        self, statuses: dict[str, Status], eta_s: float | None, training_done: bool = False
    ) -> None:
        """statuses: of the running units; eta_s: until training ends (None: unknown);
        training_done: no training unit is left to run (the ETA no longer applies)."""
        summary = self._summary(statuses, eta_s, training_done)
        if self.live:
            self._update_bars(statuses, summary)
            return
        now, printed = time.monotonic(), False
        for name, s in statuses.items():
            last = self.said.get(name)
            changed = last is None or last[0] != s.key()
            if s.state == "queued" or not (changed or now - last[1] >= self.every_s):
                continue
            self.said[name] = (s.key(), now)
            self.echo(f"  {name}: {s.text()}")
            printed = True
        if training_done:  # once, and again as the tests running change
            if summary != self.said.get("", ("",))[0]:
                self.said[""] = (summary, now)
                self.echo(f"  {summary}")
        elif printed and eta_s is not None:  # the ETA with news of a unit
            self.echo(f"  {summary}")

    @staticmethod
    def _summary(statuses, eta_s, training_done) -> str:
        if training_done:
            testing = [n for n, s in statuses.items() if s.state == "testing"]
            return "training done" + (f"; testing {', '.join(testing)}" if testing else "")
        return f"training ends in about {duration(eta_s)}" if eta_s is not None else ""

    def _free_position(self) -> int:
        """The lowest line under the units bar no running unit's bar holds (two bars on
        one line overwrite each other's ends: `testing]ng]`)."""
        taken = set(self.positions.values())
        return next(p for p in range(1, len(taken) + 2) if p not in taken)

    def _update_bars(self, statuses, summary: str):
        for name in [n for n in self.bars if n not in statuses]:
            self.bars.pop(name).close()
            del self.positions[name]
        for name, s in statuses.items():
            if s.state == "queued":
                continue
            bar = self.bars.get(name)
            if bar is None:
                test = s.state == "testing"
                self.positions[name] = self._free_position()
                bar = self.bars[name] = self._tqdm(
                    total=s.total or None, desc=name, unit="ep", file=self.stream,
                    position=self.positions[name], leave=False, dynamic_ncols=True,
                    # a test's episodes come a phase at a time: an ep/s rate would mislead
                    bar_format="{desc}: {n_fmt}/{total_fmt} ep [{elapsed}{postfix}]" if test
                    else None,
                )  # fmt: skip
            if s.total and bar.total != s.total:
                bar.total = s.total
            if s.episodes > bar.n:
                bar.update(s.episodes - bar.n)
            if s.state == "training":
                bar.set_postfix_str(s.rates())
            else:  # a test's bar shows its episodes itself
                bar.set_postfix_str(f"testing: {s.phase}" if s.phase else s.state)
        if self.top is not None:
            self.top.set_postfix_str(summary)

    def unit_done(self) -> None:
        self.n_done += 1
        if self.top is not None:
            self.top.update(1)

    def close(self) -> None:
        for bar in self.bars.values():
            bar.close()
        self.bars.clear()
        self.positions.clear()
        if self.top is not None:
            self.top.close()
