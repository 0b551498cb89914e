"""The lane changes of a finished sweep's tests whose overshoot (rollout.metrics) is above
0.1 m: where each is, and the ego's lateral position and options from 5 s before its
arrival to 6 s after, every 0.3 s. Needs the test units' traces (`tests/*.npz`), which the
archives in docs/results leave out: a sweep folder, or an archive with its test units
rerun. From the repository root:

    python -m research.paper_overshoot runs/paper [--setups options combined hybrid]
"""

import argparse
from pathlib import Path

import jax
import numpy as np

from optdrive.experiments.units import load_sweep, load_traces
from optdrive.options.core import OPTION_NAMES, REASON_NAMES
from optdrive.rollout import metrics as M
from optdrive.sim.road import make_road

THRESHOLD_M = 0.1
"""Lane changes overshooting by more than this (m) are shown."""


def name(i):
    return "-" if i < 0 else OPTION_NAMES[i]


def overshoots(out: Path, setups) -> list[dict]:
    """Prints every lane change of the tests of `setups` overshooting by more than
    THRESHOLD_M, with its trace around the arrival; returns them (setup, density,
    episode, arrival step and the lane-change event)."""
    sw = load_sweep(out)
    road, dt = make_road(sw.train.sim), sw.train.sim.dt
    found = []
    for p in setups:
        dens = load_traces(out / "tests" / f"{p}.npz")["density"]
        for i, rho in enumerate(sw.test_densities):
            for e in range(dens.d.shape[1]):
                ep = jax.tree_util.tree_map(lambda x, i=i, e=e: x[i, e : e + 1], dens)
                d = np.asarray(ep.d, np.float64)
                lc = M.lane_change_steps(d, np.asarray(ep.alive, bool), ep.first, road, dt)
                ends = np.flatnonzero(np.asarray(lc["completed"])[0])
                for ev, k in zip(M.lane_change_events(ep, road, dt), ends, strict=True):
                    if ev["overshoot"] <= THRESHOLD_M:
                        continue
                    print(f"{p} at {rho:g} veh/km/lane, episode {e}, arrival at step {k}: {ev}")
                    found.append(
                        {"setup": p, "density": rho, "episode": e, "arrival": int(k), **ev}
                    )
                    lat, lon = np.asarray(ep.lat[0]), np.asarray(ep.lon[0])
                    why = np.asarray(ep.reasons[0])
                    for t in range(max(k - 50, 0), min(k + 60, d.shape[1]), 3):
                        ends_now = [REASON_NAMES[r] for r in why[t]]
                        print(
                            f"  step {t}: d {d[0, t]:.3f} m, lateral {name(lat[t])}, "
                            f"longitudinal {name(lon[t])}, reasons {ends_now}"
                        )
    return found


def main(argv=None) -> list[dict]:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("sweep", type=Path, nargs="?", default=Path("runs/paper"))
    ap.add_argument("--setups", nargs="+", default=["options", "combined", "hybrid"])
    a = ap.parse_args(argv)
    return overshoots(a.sweep, a.setups)


if __name__ == "__main__":
    main()
