"""What happens in the lane changes the safety layer cuts (issue 17's lane-change row).

    python -m research.lane_change_cuts [SETUP ...] --out docs/results/lane_change_cuts
    python -m research.lane_change_cuts --summarise    # redo the tables from cuts.json

Replays the paper tests' random-traffic episodes (`paper/sweep.json`: test seed, densities,
10 episodes x 5000 steps) of the shipped policies (`optdrive/pretrained`, `paper/`'s
selection), recording in every state which lane-change options are open and why not
(`research.diagnose.lane_change_reasons`). For every completed lane change that an
unsafe termination cut on the way (the claims row's "cut"), it reports:

- what closed the change at the cut (the onward option's reason: a vehicle beside now,
  or the target state on the way);
- the hold: the steps of the change in which no lane-change option runs (the ego keeps
  its offset), and in how many of them the onward option (the change's direction) and the
  option back (to the lane it left) were open;
- what the master chose during the hold (the lateral slot's option);
- whether holding was the better choice: at the change's first held step with the option
  back open, the master is made to take its best choice with that option (then greedy
  again), and the two episodes, the same up to that step, are compared: the discounted
  return there (gamma = 0.99, what the critic estimates), Q(back) - Q(greedy), and the
  mean reward per step over the next 100 s.

Writes `cuts.json` (every cut change) and `cuts.md` (a table per setup). One core, about
20 s per setup and density on the EPYC VM. `--densities` replays only those of the tests'
densities, `--episodes` and `--steps` only the first episodes and their first steps (the
same: JAX's partitionable threefry, its default, makes split(key, m) the first m keys of
split(key, n)); a shorter episode sees fewer of the tests' lane changes.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from optdrive.experiments import drive, sweep_test_keys
from optdrive.experiments.units import load_sweep
from optdrive.options.core import LL, LR, OPTION_NAMES
from optdrive.options.modes import get_mode
from optdrive.rollout import metrics as M
from optdrive.rollout import rollout, rollouts
from optdrive.train.pretrained import load_pretrained
from research import RESULTS
from research.diagnose import REASONS, ChoiceAt, lane_change_reasons, returns_to_go

UNSAFE = M.REASON_NAMES.index("unsafe")


def density_key(sw):
    """The density tests' key (`experiments.sweep_test_keys`)."""
    return sweep_test_keys(sw.test_seed)[1]


def replay(setup: str, sw, densities=None):
    """(env, shipped Run, [(density, probed Trajectory (E, T))]) of the density tests of
    the shipped `setup` policy: the sweep `sw`'s, at `densities` (default: all of them);
    the env is sized for all of them, as the tests'."""
    run = load_pretrained(setup)
    he = drive.scenario_env(
        drive.density_sim(sw.train.sim, sw.test_densities), sw.train.env_params(), setup
    )
    k_dens = density_key(sw)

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
    for x in sw.test_densities if densities is None else densities:
        tr = jax.device_get(fn(jnp.float32(x), run.seed_params(0)))
        out.append((float(x), tr))
    return he, run, out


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
            back_open = hold[why[e, hold, back] == 0]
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
                    "back_option": [LL, LR][back],
                    "force_at": int(back_open[0]) if back_open.size else -1,
                    "chosen": {
                        OPTION_NAMES[o]: float((chosen == o).mean()) for o in np.unique(chosen)
                    },
                }
            )
    return rows


def forced_back(he, sw, run, density: float, greedy, rows: list, window: int = 1000) -> None:
    """Adds to each row with a force_at its forced-back comparison (see the docstring)."""
    todo = [r for r in rows if r["force_at"] >= 0]
    if not todo:
        return
    names = get_mode(run.config.setup).choice_names
    lrn, ls, gamma = run.learner, run.seed_params(0), run.config.agent.gamma
    lateral = {LL: "lane_left", LR: "lane_right"}
    allowed = jnp.asarray([[n.endswith(lateral[r["back_option"]]) for n in names] for r in todo])
    keys = jax.random.split(density_key(sw), sw.test_episodes)  # as rollouts splits it
    ep = np.array([r["episode"] for r in todo])
    t_f = jnp.asarray([r["force_at"] for r in todo], jnp.int32)
    x = jnp.float32(density)  # traced, as in replay: the same program up to the forced step
    p = he.default_params.replace(density_min=x, density_max=x)
    # greedy, except at t_force: the best open choice within any mask it is given
    policy = ChoiceAt(lrn)

    def one(k, t, a, p):
        def probe(hs, pp):  # Q(best choice with the option back) - Q(greedy choice)
            obs = he.env.observe(hs.sim, pp)
            q = lrn.choice_values(ls, obs)
            _, g = lrn.greedy(ls, obs, hs.mask)
            _, b = lrn.greedy(ls, obs, hs.mask & a)
            return q[b] - q[g]

        return rollout(
            he, policy, k, sw.test_steps, params=p, policy_params=(ls, t, a), probe=probe
        )

    fn = jax.jit(jax.vmap(one, (0, 0, 0, None)))
    # the greedy reference is the same program with no forced step (t = -1): another
    # program (the replay's) may differ in the last bit and so drift over thousands of steps
    g = jax.device_get(fn(keys[ep], jnp.full_like(t_f, -1), allowed, p))
    f = jax.device_get(fn(keys[ep], t_f, allowed, p))
    gr, fr = np.asarray(g.reward), np.asarray(f.reward)
    g_ret, f_ret = returns_to_go(gr, gamma), returns_to_go(fr, gamma)
    gd, d_replay = np.asarray(g.d), np.asarray(greedy.d)[ep]
    for i, r in enumerate(todo):
        t = r["force_at"]
        end = min(t + window, gr.shape[1])
        r["forced_back"] = {
            "same_before": bool(np.array_equal(gr[i, :t], fr[i, :t])),
            # how far the reference drifted from the replayed test episode by the forced step
            "reference_offset_m": float(np.abs(gd[i, : t + 1] - d_replay[i, : t + 1]).max()),
            "return_forced_minus_greedy": float(f_ret[i, t] - g_ret[i, t]),
            "reward_per_step_forced_minus_greedy": float(fr[i, t:end].mean() - gr[i, t:end].mean()),
            "q_back_minus_greedy": float(np.asarray(g.probe)[i, t]),
            "took_back": bool(np.isin(np.asarray(f.lat)[i, t], (LL, LR))),
        }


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
        "forced_back": _forced_summary([r["forced_back"] for r in rows if "forced_back" in r]),
    }


# A reference episode that drifted further than this from the replayed test episode by
# the forced step is no longer the state that was cut: its comparison is left out.
DRIFT_M = 1e-3


def _forced_summary(every: list) -> dict | None:
    f = [x for x in every if x["reference_offset_m"] <= DRIFT_M]
    if not f:
        return None
    ret = np.array([x["return_forced_minus_greedy"] for x in f])
    rps = np.array([x["reward_per_step_forced_minus_greedy"] for x in f])
    return {
        "n": len(f),
        "drifted": len(every) - len(f),
        "same_before": all(x["same_before"] for x in f),
        "reference_offset_m_max": max(x["reference_offset_m"] for x in f),
        "took_back": sum(x["took_back"] for x in f),
        "q_back_minus_greedy_mean": float(np.mean([x["q_back_minus_greedy"] for x in f])),
        "return_diff_mean": float(ret.mean()),
        "return_diff_positive": int((ret > 0).sum()),
        "reward_per_step_diff_mean": float(rps.mean()),
        "reward_per_step_diff_positive": int((rps > 0).sum()),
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
    lines += [
        "",
        "Forced back at the first held step with the option back open, then greedy (the same"
        " episode up to that step):",
        "",
        "| setup | forced states | Q(back) - Q(greedy) | discounted return, forced - greedy"
        " (> 0) | reward per step over 100 s, forced - greedy (> 0) |",
        "|---|---|---|---|---|",
    ]
    notes = []
    for s in res["summaries"]:
        f = s.get("forced_back")
        if not f:
            continue
        lines.append(
            f"| {s['setup']} | {f['n']} | {f['q_back_minus_greedy_mean']:+.2f}"
            f" | {f['return_diff_mean']:+.2f} ({f['return_diff_positive']} of {f['n']})"
            f" | {f['reward_per_step_diff_mean']:+.4f} ({f['reward_per_step_diff_positive']}"
            f" of {f['n']}) |"
        )
        notes.append(
            f"{s['setup']}: forced and reference the same before the forced step:"
            f" {f['same_before']}; the reference's largest lateral distance from the replayed"
            f" test episode up to it: {f['reference_offset_m_max']:.2g} m"
            f" ({f['drifted']} left out: drifted more than {DRIFT_M:g} m)"
        )
    lines += [""] + [f"- {n}" for n in notes]
    return "\n".join(lines) + "\n"


def main(argv=None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("setups", nargs="*", default=["options", "combined", "hybrid"])
    ap.add_argument("--sweep", type=Path, default=RESULTS / "paper")
    ap.add_argument("--out", type=Path, default=RESULTS / "lane_change_cuts")
    ap.add_argument(
        "--summarise", action="store_true", help="only redo the summaries of OUT/cuts.json"
    )
    ap.add_argument("--densities", type=float, nargs="+", help="of the sweep's test densities")
    ap.add_argument("--episodes", type=int, help="episodes per density (smoke runs)")
    ap.add_argument("--steps", type=int, help="steps per episode (smoke runs)")
    a = ap.parse_args(argv)
    if a.summarise:
        res = json.loads((a.out / "cuts.json").read_text())
        n = {s["setup"]: s["changes"] for s in res["summaries"]}
        res["summaries"] = [summary(k, rows, n[k]) for k, rows in res["changes"].items()]
        (a.out / "cuts.json").write_text(json.dumps(res, indent=1))
        (a.out / "cuts.md").write_text(markdown(res))
        return res
    sw = load_sweep(a.sweep)
    if a.densities and not set(a.densities) <= set(sw.test_densities):
        ap.error(f"--densities {a.densities}: the sweep's are {list(sw.test_densities)}")
    sw = dataclasses.replace(
        sw,
        test_episodes=a.episodes or sw.test_episodes,
        test_steps=a.steps or sw.test_steps,
    )
    res: dict = {"summaries": [], "changes": {}}
    for setup in a.setups:
        he, run, trs = replay(setup, sw, a.densities)
        road, dt = he.env.road, he.env.config.dt
        rows, n = [], 0
        for x, tr in trs:
            n += M.lane_change_stats(tr, road, dt)["count"]
            found = cut_changes(tr, road, dt, x)
            forced_back(he, sw, run, x, tr, found)
            rows += found
        res["changes"][setup] = rows
        res["summaries"].append(summary(setup, rows, n))
        print(markdown({"summaries": res["summaries"][-1:]}), flush=True)
    a.out.mkdir(parents=True, exist_ok=True)
    (a.out / "cuts.json").write_text(json.dumps(res, indent=1))
    (a.out / "cuts.md").write_text(markdown(res))
    return res


if __name__ == "__main__":
    main()
