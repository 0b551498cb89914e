"""Score the test traces of sweeps under both keep-right rules (EnvParams.keep_right_rule),
as a markdown table: mean test reward per density of each driver, under the rule it
trained with and under the other one (only the right-lane term changes; the driving is
the same). From the repository root, on sweep folders that still hold tests/*.npz:

    python -m research.keep_right_rescore runs/kr0 runs/kr1

Its table for the keep-right study: `git show 02a35a6:docs/results/keep_right_rule/rescore.md`.
"""

import argparse
from pathlib import Path

import numpy as np

from optdrive.experiments.units import load_sweep, load_traces
from optdrive.rollout.metrics import reward_costs
from optdrive.sim.road import make_road


def rescore(sweeps) -> list[dict]:
    """Prints the table; returns its rows: sweep, trained and scored rule, driver, and the
    mean reward per test density."""
    print("| sweep (trained under rule) | driver | scored under rule | reward per density |")
    print("|---|---|---|---|")
    rows = []
    for run in map(Path, sweeps):
        sw = load_sweep(run)
        params, road = sw.train.env_params(), make_road(sw.train.sim)
        for trace in sorted((run / "tests").glob("*.npz")):
            tr = load_traces(trace)["density"]  # (D, E, T)
            for rule in (0.0, 1.0):
                costs = reward_costs(tr, road, params.replace(keep_right_rule=rule))
                reward = 1.0 - sum(np.asarray(c, np.float64) for c in costs.values())
                per_density = reward.mean(-1)
                cells = ", ".join(
                    f"{x:g}: {r:.3f}" for x, r in zip(sw.test_densities, per_density, strict=True)
                )
                trained = float(params.keep_right_rule)
                print(f"| {run.name} ({trained:g}) | {trace.stem} | {rule:g} | {cells} |")
                rows.append(
                    {
                        "sweep": str(run),
                        "trained_rule": trained,
                        "driver": trace.stem,
                        "rule": rule,
                        "reward": dict(zip(sw.test_densities, per_density.tolist(), strict=True)),
                    }
                )
    return rows


def main(argv=None) -> list[dict]:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("sweeps", nargs="+", type=Path, help="sweep folders with tests/*.npz")
    return rescore(ap.parse_args(argv).sweeps)


if __name__ == "__main__":
    main()
