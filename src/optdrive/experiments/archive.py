"""Keep a sweep's results without its training checkpoints.

    optdrive archive --sweep runs/paper --dest docs/results/paper/run

A paper-budget training unit checkpoints ten 1e6-transition replay buffers (several GB);
nothing after its training needs them. The archive holds what the tests and the report
read: sweep.json, units/ (every finished unit's result and the log), tests/, gifs/, the
report files and figures, seeds/ (every seed's tests, `optdrive test-seeds`), and each
finished training unit's run directory without checkpoint.npz, replay/ and tb/, its
params/ cut, once every seed group of the setup is trained, to the evaluation the paper's
selection picks and each of its seeds' own picks (the selection rule applied to that seed
alone, which `optdrive test-seeds` tests; final.npz stays). Unfinished training units are
left out: without their checkpoint they could not resume.

Copy an archive back (`cp -r ARCHIVE runs/paper`) and `optdrive reproduce` there skips its
finished units and runs the rest: a protocol longer than one sitting can be done in parts.
"""

from __future__ import annotations

import shutil
from dataclasses import dataclass
from pathlib import Path

from optdrive.experiments.seeds import SEEDS_DIR, own_picks
from optdrive.experiments.units import (
    GIF_DIR,
    TEST_DIR,
    UNIT_DIR,
    Unit,
    finished,
    load_sweep,
    run_dir,
    select,
)

TOP_FILES = ("sweep.json", "report.md", "report.html", "results.json")
LEFT_OUT = ("checkpoint.npz", "replay", "tb")  # in a run directory


def archive_sweep(out: Path, dest: Path) -> dict:
    """Copy the sweep folder `out` to `dest` (a new folder) as the module docstring says.
    Returns {"units": finished unit names, "left_out": unfinished training units}."""
    out, dest = Path(out), Path(dest)
    sw = load_sweep(out)
    if dest.exists():
        raise ValueError(f"dest={dest}: already exists (archive into a new folder)")
    tmp = dest.with_name(dest.name + ".partial")
    if tmp.exists():
        shutil.rmtree(tmp)
    tmp.mkdir(parents=True)
    for name in TOP_FILES:
        if (out / name).exists():
            shutil.copy2(out / name, tmp / name)
    for sub in (UNIT_DIR, TEST_DIR, GIF_DIR, "figures", SEEDS_DIR):
        if (out / sub).is_dir():
            shutil.copytree(out / sub, tmp / sub, ignore=shutil.ignore_patterns("*.started"))
    done, left = [], []
    for u in sw.units():
        (done if finished(out, u) else left).append(u)
    for s in sw.setups:
        groups = [Unit("train", s, g) for g in range(sw.seed_groups)]
        keep = None  # {group: files}: every evaluation's params, until the selection is known
        if all(g in done for g in groups):
            chosen = f"ep{select(out, sw, s)['episode']:04d}.npz"
            keep = {g: {chosen} for g in range(sw.seed_groups)}
            for p in own_picks(out, sw, s).values():
                keep[p["group"]].add(f"ep{p['episode']:04d}.npz")
        for u in groups:
            if u not in done:
                continue
            src, to = run_dir(out, s, u.group), run_dir(tmp, s, u.group)
            shutil.copytree(src, to, ignore=shutil.ignore_patterns(*LEFT_OUT))
            if keep is not None:
                for p in (to / "params").glob("*.npz"):
                    if p.name not in keep[u.group]:
                        p.unlink()
    tmp.rename(dest)
    return {
        "units": [u.name for u in done],
        "left_out": [u.name for u in left if u.kind == "train"],
    }


@dataclass
class Archive:
    """Keep a sweep's results without its training checkpoints (optdrive.experiments.archive)."""

    sweep: Path
    """An `optdrive reproduce` output folder (finished or not)."""
    dest: Path
    """A new folder for the archive."""


def main(cmd: Archive) -> dict:
    got = archive_sweep(cmd.sweep, cmd.dest)
    print(f"{cmd.dest}: {len(got['units'])} finished units")
    if got["left_out"]:
        print(f"  left out (unfinished, no checkpoint kept): {', '.join(got['left_out'])}")
    return got
