"""Score the test traces of sweeps under both keep-right rules (EnvParams.keep_right_rule),
as a markdown table: mean test reward per density of each driver, under the rule it
trained with and under the other one (only the right-lane term changes; the driving is
the same). From the repository root, on sweep folders that still hold tests/*.npz:

    python docs/results/keep_right_rule/rescore.py runs/kr0 runs/kr1
"""

import json
import sys
from pathlib import Path

import numpy as np

from optdrive.experiments.config import Sweep
from optdrive.experiments.units import load_traces
from optdrive.rollout.metrics import reward_costs
from optdrive.sim.road import make_road

print("| sweep (trained under rule) | driver | scored under rule | reward per density |")
print("|---|---|---|---|")
for run in map(Path, sys.argv[1:]):
    sw = Sweep.from_dict(json.loads((run / "sweep.json").read_text()))
    params, road = sw.train.env_params(), make_road(sw.train.sim)
    for trace in sorted((run / "tests").glob("*.npz")):
        tr = load_traces(trace)["density"]  # (D, E, T)
        for rule in (0.0, 1.0):
            costs = reward_costs(tr, road, params.replace(keep_right_rule=rule))
            reward = 1.0 - sum(np.asarray(c, np.float64) for c in costs.values())
            cells = ", ".join(
                f"{x:g}: {r:.3f}" for x, r in zip(sw.test_densities, reward.mean(-1), strict=True)
            )
            print(
                f"| {run.name} ({params.keep_right_rule:g}) | {trace.stem} | {rule:g} | {cells} |"
            )
