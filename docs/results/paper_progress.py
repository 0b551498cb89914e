"""The finished training units of a sweep done in parts, as a markdown table: wall-clock by
phase, episode throughput, evaluation scores after 2/3 of training, collisions, and the
commit and host each ran on. From the repository root:

    python docs/results/paper_progress.py docs/results/paper
"""

import csv
import json
import sys
from pathlib import Path

import numpy as np

out = Path(sys.argv[1] if len(sys.argv) > 1 else "docs/results/paper")
sweep = json.loads((out / "sweep.json").read_text())
episodes = sweep["train"]["episodes"]
late = 2 * episodes // 3

print(
    "| unit | wall-clock (s): total / episodes / evaluations / checkpoints / first episode "
    "| seed-steps/s (episodes) | mean evaluation reward after 2/3, per seed "
    "| ego collisions: training / evaluations | lane changes per episode (last 10) "
    "| commit, host |"
)
print("|---|---|---|---|---|---|---|")
for path in sorted((out / "units").glob("train-*.json")):
    unit = json.loads(path.read_text())
    s = unit["summary"]
    ph = s["phases_s"]
    run = out / unit["run"]
    ev = list(csv.DictReader(open(run / "eval.csv")))
    ep = list(csv.DictReader(open(run / "episodes.csv")))
    by_seed = {}
    for r in ev:
        if int(r["episode"]) >= late:
            by_seed.setdefault(int(r["seed"]), []).append(float(r["reward_mean"]))
    scores = " / ".join(f"{np.mean(v):.3f}" for _, v in sorted(by_seed.items()))
    coll_train = sum(float(r["collisions"]) for r in ep)
    coll_eval = sum(float(r["collisions"]) for r in ev)
    last = [float(r["lc_completed"]) for r in ep if int(r["episode"]) > episodes - 10]
    rate = s["seeds"] * s["env_steps_per_seed"] / ph["episodes"]
    print(
        f"| {unit['unit']} | {unit['unit_wall_s']:.0f} / {ph['episodes']:.0f} / "
        f"{ph['evaluations']:.0f} / {ph['checkpoints']:.0f} / {ph['first_episode']:.0f} "
        f"| {rate:,.0f} | {scores} | {coll_train:.0f} / {coll_eval:.0f} "
        f"| {np.mean(last):.1f} | {unit.get('commit')}, {unit['host']['cpu']} |"
    )
