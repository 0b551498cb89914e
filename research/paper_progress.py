"""The finished training units of a sweep done in parts, as a markdown table: wall-clock by
phase, episode throughput, evaluation scores after 2/3 of training, collisions, and the
commit and host each ran on. From the repository root:

    python -m research.paper_progress docs/results/paper
"""

import argparse
import csv
import json
from pathlib import Path

import numpy as np

from research import RESULTS


def progress(out: Path) -> list[str]:
    """The table's lines (header first) for the sweep folder `out`."""
    sweep = json.loads((out / "sweep.json").read_text())
    episodes = sweep["train"]["episodes"]
    late = 2 * episodes // 3
    lines = [
        "| unit | wall-clock (s): total / episodes / evaluations / checkpoints / first episode "
        "| seed-steps/s (episodes) | mean evaluation reward after 2/3, per seed "
        "| ego collisions: training / evaluations | lane changes per episode (last 10) "
        "| commit, host |",
        "|---|---|---|---|---|---|---|",
    ]
    for path in sorted((out / "units").glob("train-*.json")):
        unit = json.loads(path.read_text())
        s = unit["summary"]
        ph = s["phases_s"]
        run = out / unit["run"]
        with open(run / "eval.csv") as f:
            ev = list(csv.DictReader(f))
        with open(run / "episodes.csv") as f:
            ep = list(csv.DictReader(f))
        by_seed = {}
        for r in ev:
            if int(r["episode"]) >= late:
                by_seed.setdefault(int(r["seed"]), []).append(float(r["reward_mean"]))
        scores = " / ".join(f"{np.mean(v):.3f}" for _, v in sorted(by_seed.items()))
        coll_train = sum(float(r["collisions"]) for r in ep)
        coll_eval = sum(float(r["collisions"]) for r in ev)
        last = [float(r["lc_completed"]) for r in ep if int(r["episode"]) > episodes - 10]
        rate = s["seeds"] * s["env_steps_per_seed"] / ph["episodes"]
        lines.append(
            f"| {unit['unit']} | {unit['unit_wall_s']:.0f} / {ph['episodes']:.0f} / "
            f"{ph['evaluations']:.0f} / {ph['checkpoints']:.0f} / {ph['first_episode']:.0f} "
            f"| {rate:,.0f} | {scores} | {coll_train:.0f} / {coll_eval:.0f} "
            f"| {np.mean(last):.1f} | {unit.get('commit')}, {unit['host']['cpu']} |"
        )
    return lines


def main(argv=None) -> list[str]:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("sweep", type=Path, nargs="?", default=RESULTS / "paper")
    lines = progress(ap.parse_args(argv).sweep)
    print("\n".join(lines))
    return lines


if __name__ == "__main__":
    main()
