"""What happens in the lane changes the safety layer cuts (issue 17's lane-change row).

    python docs/results/lane_change_cuts.py [SETUP ...] --out docs/results/lane_change_cuts

Replays the paper tests' random-traffic episodes (`paper/sweep.json`: test seed, densities,
10 episodes x 5000 steps) of the shipped policies (`optdrive/pretrained`, `paper/`'s
selection), recording in every state which lane-change options are open and why not
(`experiments.diagnose.lane_change_reasons`). For every completed lane change that an
unsafe termination cut on the way (the claims row's "cut"), it reports:

- what closed the change at the cut (the onward option's reason: a vehicle beside now,
  or the target state on the way);
- the hold: the steps of the change in which no lane-change option runs (the ego keeps
  its offset), and in how many of them the onward option (the change's direction) and the
  option back (to the lane it left) were open;
- what the master chose during the hold (the lateral slot's option).

Writes `cuts.json` (every cut change) and `cuts.md` (a table per setup). One core, about
20 s per setup and density on the EPYC VM.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from optdrive.experiments import drive
from optdrive.experiments.diagnose import REASONS, lane_change_reasons
from optdrive.experiments.units import load_sweep
from optdrive.options.core import LL, LR, OPTION_NAMES
from optdrive.rollout import metrics as M
from optdrive.rollout import rollouts
from optdrive.train.pretrained import load_pretrained

UNSAFE = M.REASON_NAMES.index("unsafe")


def replay(setup: str, sweep_dir: Path) -> tuple[dict, list]:
    """Probed density-test traces of the shipped `setup` policy: arrays (D, E, T, ...)."""
    sw = load_sweep(sweep_dir)
    run = load_pretrained(setup)
    he = drive.scenario_env(
        drive.density_sim(sw.train.sim, sw.test_densities), sw.train.env_params(), setup
    )
    k_dens = jax.random.split(jax.random.PRNGKey(sw.test_seed))[1]  # as experiments.units

    def probe(hs, p):
        return {"why": lane_change_reasons(he, hs)}

    def at(x, pp):
        p = he.default_params.replace(density_min=x, density_max=x)
        return rollouts(
            he, run.policy, k_dens, sw.test_steps, sw.test_episodes, params=p,
            policy_params=pp, probe=probe,
        )  # fmt: skip

    fn = jax.jit(at)
    out = []
    for x in sw.test_densities:
        tr = jax.device_get(fn(jnp.float32(x), run.seed_params(0)))
        out.append(tr)
    return he, sw, out


def cut_changes(tr, road, dt: float, density: float) -> list[dict]:
    """Every completed lane change of `tr` (leaves (E, T)) with an unsafe lateral
    termination on the way, with its hold: the steps of the change without a lane-change
    option running (after the cuts)."""
    d = np.asarray(tr.d)
    lat = np.asarray(tr.lat)
    reasons = np.asarray(tr.reasons)[..., 1]
    why = np.asarray(tr.probe["why"])  # (E, T, 2): LL, LR
    lc = jax.tree_util.tree_map(
        np.asarray, M.lane_change_steps(d, np.asarray(tr.alive), np.asarray(tr.first), road, dt)
    )
    rows = []
    for e in range(d.shape[0]):
        for k in np.flatnonzero(lc["completed"][e]):
            n = int(round(lc["time"][e, k] / dt))
            s = k - n + 1
            cuts = s + np.flatnonzero(reasons[e, s : k + 1] == UNSAFE)
            if not cuts.size:
                continue
            c = int(cuts[0])
            left = int(road.lane_of(d[e, k])) > int(lc["origin"][e, k])
            onward, back = (0, 1) if left else (1, 0)
            # held: the steps of the change in which no lane-change option runs
            hold = s + np.flatnonzero(~np.isin(lat[e, s : k + 1], (LL, LR)))
            chosen = lat[e, hold]
            rows.append(
                {
                    "density": density,
                    "episode": e,
                    "start": int(s),
                    "time_s": float(lc["time"][e, k]),
                    "cuts": int(cuts.size),
                    "offset_at_cut_m": float(d[e, c] - road.lane_center(road.lane_of(d[e, c]))),
                    "closed_by": REASONS[int(why[e, c, onward])],  # at the first cut
                    "hold_s": hold.size * dt,
                    "onward_open": float((why[e, hold, onward] == 0).mean()) if hold.size else 0.0,
                    "back_open": float((why[e, hold, back] == 0).mean()) if hold.size else 0.0,
                    "chosen": {
                        OPTION_NAMES[o]: float((chosen == o).mean()) for o in np.unique(chosen)
                    },
                }
            )
    return rows


def summary(setup: str, rows: list, n_changes: int) -> dict:
    hold = np.array([r["hold_s"] for r in rows])
    w = np.maximum(hold, 1e-9)
    chosen: dict = {}
    for r in rows:
        for o, share in r["chosen"].items():
            chosen[o] = chosen.get(o, 0.0) + share * r["hold_s"]
    total = max(hold.sum(), 1e-9)
    return {
        "setup": setup,
        "changes": n_changes,
        "cut": len(rows),
        "time_s_cut": [r["time_s"] for r in rows],
        "hold_s": hold.tolist(),
        "closed_by": {k: sum(r["closed_by"] == k for r in rows) for k in REASONS},
        "onward_open_share": float((np.array([r["onward_open"] for r in rows]) * w).sum() / w.sum())
        if rows
        else None,
        "back_open_share": float((np.array([r["back_open"] for r in rows]) * w).sum() / w.sum())
        if rows
        else None,
        "chosen_share": {o: x / total for o, x in sorted(chosen.items(), key=lambda t: -t[1])},
    }


def markdown(res: dict) -> str:
    lines = [
        "| setup | changes | cut | cut changes: time (s) | held (s): mean / max"
        " | closed by (first cut) | onward open in the hold | back open in the hold"
        " | master's lateral choice in the hold |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for s in res["summaries"]:
        if not s["cut"]:
            lines.append(f"| {s['setup']} | {s['changes']} | 0 | - | - | - | - | - | - |")
            continue
        t, h = np.array(s["time_s_cut"]), np.array(s["hold_s"])
        closed = ", ".join(f"{k} {n}" for k, n in s["closed_by"].items() if n)
        ch = ", ".join(f"{o} {100 * x:.0f} %" for o, x in s["chosen_share"].items())
        lines.append(
            f"| {s['setup']} | {s['changes']} | {s['cut']} | {t.mean():.1f} (median"
            f" {np.median(t):.1f}, max {t.max():.1f}) | {h.mean():.1f} / {h.max():.1f}"
            f" | {closed} | {100 * s['onward_open_share']:.0f} %"
            f" | {100 * s['back_open_share']:.0f} % | {ch} |"
        )
    return "\n".join(lines) + "\n"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("setups", nargs="*", default=["options", "combined", "hybrid"])
    ap.add_argument("--sweep", type=Path, default=Path(__file__).parent / "paper")
    ap.add_argument("--out", type=Path, default=Path(__file__).parent / "lane_change_cuts")
    a = ap.parse_args()
    res: dict = {"summaries": [], "changes": {}}
    for setup in a.setups:
        he, sw, trs = replay(setup, a.sweep)
        road, dt = he.env.road, he.env.config.dt
        rows, n = [], 0
        for x, tr in zip(sw.test_densities, trs, strict=True):
            n += M.lane_change_stats(tr, road, dt)["count"]
            rows += cut_changes(tr, road, dt, float(x))
        res["changes"][setup] = rows
        res["summaries"].append(summary(setup, rows, n))
        print(markdown({"summaries": res["summaries"][-1:]}), flush=True)
    a.out.mkdir(parents=True, exist_ok=True)
    (a.out / "cuts.json").write_text(json.dumps(res, indent=1))
    (a.out / "cuts.md").write_text(markdown(res))


if __name__ == "__main__":
    main()
