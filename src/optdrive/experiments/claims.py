"""The paper's claims beside our measurements: holds / does not hold / not measured.

Each check reads the report's data (`report.collect`) and returns one row {claim,
measured, verdict, test}: `test` says in words what turns the paper's sentence into a
verdict; a failing row adds, after "why", the measurements that say why it fails (which
reward terms, which phases, where the jerk is). The thresholds are the module's
constants; none is tuned to a result.
"""

from __future__ import annotations

import numpy as np

from optdrive.options.modes import COMBINED, CONTINUOUS, HYBRID, OPTIONS
from optdrive.rollout.metrics import COSTS

# the setups the paper's sentences name, by their registered modes
CONT, OPT, COMB, HYB = (m.name for m in (CONTINUOUS, OPTIONS, COMBINED, HYBRID))
HOLDS, FAILS, NOT_MEASURED = "holds", "does not hold", "not measured"
OPTION_SETUPS = (OPT, COMB, HYB)
CONVERGED_BY = 3e5
"""'About 2e5 steps' read as by 3e5 environment steps per seed."""
PLATEAU_TOL = 0.1
"""A converged curve stays within this share of its total rise of its later mean."""
PLATEAU_TAIL = 1e5
"""... for at least this many environment steps after the convergence point."""
SLOWDOWN = {OPT: 0.10, COMB: 0.20, HYB: 0.30}
"""The paper's wall-clock slowdowns against continuous; 'roughly' = within SLOWDOWN_TOL."""
SLOWDOWN_TOL = 0.10
CENTRED_M = 0.10
"""'Almost no deviation from the lane centre': a mean centre offset below this (m)."""
JUMP_MS2 = 0.5
"""A 'discrete jump' of the velocity: the acceleration changes by more than this (m/s^2)
from one 0.1 s step to the next (a jerk above 5 m/s^3)."""
LATERAL_MS = 0.1
"""Moving sideways (a lane change, or the continuous policy's drift): a lateral speed
above this (m/s); a 3.6 m lane change in 5 s averages 0.7 m/s."""


def _row(claim, measured, verdict, test=""):
    return {"claim": claim, "measured": measured, "verdict": verdict, "test": test}


def convergence_step(env_steps, curves, alpha: float = 1.0) -> float:
    """First step from which the mean curve (EMA-smoothed if alpha < 1) stays within
    PLATEAU_TOL of its total rise of its own mean from there on, with at least PLATEAU_TAIL
    steps of curve after it; NaN if it never settles. The level comes from the curve after
    the point, not from the end of the run: a run cut short while still rising has no
    convergence point (it leaves any band it entered), rather than one dated against its
    unfinished last third."""
    from optdrive.rollout.metrics import ema

    x = np.asarray(env_steps, np.float64)
    y = ema(np.mean(np.asarray(curves, np.float64), axis=0), alpha)
    tol = PLATEAU_TOL * max(float(y.max() - y[0]), 1e-9)
    for i in range(len(y)):
        if x[-1] - x[i] < PLATEAU_TAIL:
            break
        if np.all(np.abs(y[i:] - y[i:].mean()) <= tol):
            return float(x[i])
    return float("nan")


def no_crashes(data):
    tr, te = data["training"], data["tests"]
    n_tr = sum(t["train_collisions"] for t in tr.values())
    n_ev = sum(t["eval_collisions"] for t in tr.values())
    n_te = sum(te[s]["test_collisions"] for s in tr)
    ok = n_tr == n_ev == n_te == 0
    return _row(
        "No crashes in training and evaluation",
        f"ego collisions: {n_tr} in training, {n_ev} in evaluations, {n_te} in the tests",
        HOLDS if ok else FAILS,
        "no ego collision anywhere",
    )


def hybrid_best(data):
    claim = "Hybrid options best in evaluation reward, with the lowest spread across seeds"
    tr = data["training"]
    if HYB not in tr or len(tr) < 2:
        return _row(claim, "needs the hybrid setup and another one", NOT_MEASURED)
    score = {s: float(np.mean(t["final_scores"])) for s, t in tr.items()}
    spread = {s: float(np.ptp(t["final_scores"])) for s, t in tr.items()}
    text = "; ".join(f"{s} {score[s]:.3f} (spread {spread[s]:.3f})" for s in tr)
    if min(len(t["final_scores"]) for t in tr.values()) < 2:
        return _row(claim, text + " (one seed: no spread)", NOT_MEASURED)
    best, tight = max(score, key=score.get), min(spread, key=spread.get)
    ok = best == HYB and tight == HYB
    test = "hybrid has the highest mean and the smallest max - min over seeds"
    text = "mean reward after 2/3 of training: " + text
    if not ok:
        why = []
        if best != HYB:  # by which reward terms, on the tests inside the training range
            why.append(f"{best} leads hybrid by {score[best] - score['hybrid']:.3f}")
            te, top = data["tests"], data.get("train_density_max")
            if best in te and HYB in te and top is not None:
                dens = np.asarray(te[HYB]["density"]["densities"], np.float64)
                inside = np.flatnonzero(dens <= top)
                if inside.size:
                    mine, other = te[HYB]["density"], te[best]["density"]
                    diff = np.mean(
                        np.asarray(mine["reward_mean"]["mean"], np.float64)[inside]
                        - np.asarray(other["reward_mean"]["mean"], np.float64)[inside]
                    )
                    why.append(
                        f"the selected hybrid policy against the selected {best} at the test "
                        f"densities inside the training range {dens[inside].tolist()}: "
                        f"{diff:+.3f} ({_cost_gap(mine, other, inside)})"
                    )
        if tight != HYB:
            why.append(f"{tight} has the smallest spread")
        text += "; why: " + "; ".join(why)
    return _row(claim, text, HOLDS if ok else FAILS, test)


def convergence(data):
    claim = "Continuous and hybrid converge by about 2e5 steps; single options slower"
    tr = data["training"]
    if not {CONT, HYB, OPT} <= set(tr):
        return _row(claim, "needs the continuous, hybrid and options setups", NOT_MEASURED)
    conv = {s: convergence_step(t["env_steps"], t["reward_mean"]) for s, t in tr.items()}
    text = "; ".join(f"{s} {conv[s]:.3g}" for s in tr) + " steps (nan: not settled)"
    test = (
        f"converged = the mean curve stays within {PLATEAU_TOL:.0%} of its rise of its later "
        f"mean for >= {PLATEAU_TAIL:.0e} steps; continuous and hybrid by {CONVERGED_BY:.0e}, "
        "options later (or never)"
    )
    total = tr[HYB]["env_steps"][-1]
    if total < CONVERGED_BY + PLATEAU_TAIL:
        why = f"; training stopped at {total:.3g} steps per seed (too short to tell)"
        return _row(claim, text + why, NOT_MEASURED, test)
    fast = max(conv[CONT], conv[HYB])  # NaN if either never settles
    ok = fast <= CONVERGED_BY and not conv[OPT] <= fast
    return _row(claim, text, HOLDS if ok else FAILS, test)


LOSSES_SHOWN = 4  # the worst losing pairs the row details (a short run may lose many)


def _cost_gap(mine: dict, other: dict, i) -> str:
    """Where a policy's reward at density index (or indices) i goes against another
    driver's: the terms of rollout.metrics.reward_costs whose means (over i) differ by
    0.005 or more, largest first; a positive number is reward the policy gains."""
    diffs = []
    for k in COSTS:
        if k in mine and k in other:
            gap = np.mean(np.asarray(mine[k]["mean"], np.float64)[i]) - np.mean(
                np.asarray(other[k]["mean"], np.float64)[i]
            )
            diffs.append((float(gap), k.removeprefix("cost_")))
    if not diffs:
        return "no reward terms recorded"
    big = sorted((x for x in diffs if abs(x[0]) >= 0.005), key=lambda x: -abs(x[0]))
    return ", ".join(f"{name} {-x:+.3f}" for x, name in big) or "no term differs by 0.005"


def beats_idm(data):
    claim = "Every learned policy beats IDM/MOBIL at every density"
    te = data["tests"]
    idm_d = te["idm"]["density"]
    idm = np.asarray(idm_d["reward_mean"]["mean"], np.float64)
    dens = idm_d["densities"]
    worst, wins, total, losses = np.inf, 0, 0, []
    for s in data["training"]:
        mine = te[s]["density"]
        margin = np.asarray(mine["reward_mean"]["mean"], np.float64) - idm
        wins += int((margin > 0).sum())
        total += margin.size
        worst = min(worst, float(margin.min()))
        losses += [
            (margin[i], f"{s} at {dens[i]:g}: {margin[i]:+.3f} ({_cost_gap(mine, idm_d, i)})")
            for i in np.flatnonzero(margin <= 0)
        ]
    if total == 0:
        return _row(claim, "no learned policy", NOT_MEASURED)
    text = (
        f"{wins} of {total} (policy, density) pairs at densities {list(dens)}; "
        f"smallest margin {worst:+.3f}"
    )
    if losses:  # what the worst losing pairs give up against IDM/MOBIL, by reward term
        losses.sort(key=lambda x: x[0])
        text += "; lost by reward term against IDM/MOBIL: "
        text += "; ".join(t for _, t in losses[:LOSSES_SHOWN])
        if len(losses) > LOSSES_SHOWN:
            text += f"; {len(losses) - LOSSES_SHOWN} more pairs (tests.<policy>.density.cost_*)"
    return _row(claim, text, HOLDS if wins == total else FAILS, "higher mean reward in every pair")


def lane_changes(data):
    claim = (
        "Option policies change lanes in about 5 s with little spread and no overshoot; "
        "the continuous baseline is more variable"
    )
    te = data["tests"]
    parts, ok, missing = [], True, []
    stds = {}
    for s in (*OPTION_SETUPS, CONT):
        if s not in data["training"]:
            continue
        lc = te[s]["lane_changes"]
        if lc["count"] == 0:
            missing.append(s)
            continue
        t, o = lc["time"], lc["overshoot"]
        stds[s] = t["std"]
        part = f"{s}: {lc['count']} changes, {t['mean']:.2f} +- {t['std']:.2f} s"
        if lc.get("cut"):  # why the spread: changes the safety layer broke off on the way
            u = lc["time_uncut"]
            part += (
                f" ({lc['cut']} cut by an unsafe termination; the other "
                f"{lc['count'] - lc['cut']}: {u['mean']:.2f} +- {u['std']:.2f} s)"
            )
        parts.append(part + f", overshoot <= {o['max']:.2f} m")
        if s in OPTION_SETUPS:
            ok &= 4.0 <= t["mean"] <= 6.0 and t["std"] <= 0.5 and o["max"] <= 0.1
    text = "; ".join(parts) or "no lane changes"
    test = (
        "one change runs from leaving the old lane's centre band to arriving centred in the "
        "new one; option setups: mean in [4, 6] s, std <= 0.5 s, overshoot <= 0.1 m; "
        "continuous: a larger std than each option setup"
    )
    if missing or CONT not in stds or not set(OPTION_SETUPS) & set(stds):
        why = f" (no lane changes: {', '.join(missing)})" if missing else ""
        return _row(claim, text + why, NOT_MEASURED, test)
    ok &= all(stds[CONT] > stds[s] for s in OPTION_SETUPS if s in stds)
    return _row(claim, text, HOLDS if ok else FAILS, test)


def combined_speed_change(data):
    claim = "The combined policy changes speed during lane changes a measurable share of the time"
    if COMB not in data["training"]:
        return _row(claim, "needs the combined setup", NOT_MEASURED)
    share = data["tests"][COMB]["speed_change_share"]
    if share is None or not np.isfinite(share):
        return _row(claim, "the combined policy changed no lanes", NOT_MEASURED)
    return _row(
        claim,
        f"{100 * share:.1f} % of its lane-change steps have a velocity change option active",
        HOLDS if share >= 0.01 else FAILS,
        ">= 1 % of its lane-change-option steps",
    )


def _density_means(data, setup, metric):
    d = data["tests"][setup]["density"]
    return np.asarray(d["densities"], np.float64), np.asarray(d[metric]["mean"], np.float64)


def high_density_best(data):
    claim = "Continuous and hybrid outperform the other policies at densities not seen in training"
    need = {CONT, HYB, OPT, COMB}
    if not need <= set(data["training"]):
        return _row(claim, "needs all four setups", NOT_MEASURED)
    top = data.get("train_density_max")
    dens, _ = _density_means(data, HYB, "reward_mean")
    sel = dens > top if top is not None else np.zeros_like(dens, bool)
    test = f"mean reward over the test densities above the training range (> {top}): "
    test += "continuous and hybrid each above options and combined"
    if not sel.any():
        return _row(claim, "no test density above the training range", NOT_MEASURED, test)
    score = {s: float(_density_means(data, s, "reward_mean")[1][sel].mean()) for s in need}
    text = "; ".join(f"{s} {score[s]:.3f}" for s in sorted(score)) + f" at {dens[sel].tolist()}"
    rival = max((OPT, COMB), key=score.get)
    ok = min(score[CONT], score[HYB]) > score[rival]
    if not ok:  # which reward terms the losing one gives up against the better option setup
        te, idx = data["tests"], np.flatnonzero(sel)
        why = [
            f"{s} against {rival}: {score[s] - score[rival]:+.3f} "
            f"({_cost_gap(te[s]['density'], te[rival]['density'], idx)})"
            for s in (CONT, HYB)
            if score[s] <= score[rival]
        ]
        text += "; why, by reward term: " + "; ".join(why)
    return _row(claim, text, HOLDS if ok else FAILS, test)


def wall_clock(data):
    claim = "Options, combined and hybrid train about 10 / 20 / 30 % slower than continuous"
    tr = data["training"]
    if not {CONT, *SLOWDOWN} <= set(tr):
        return _row(claim, "needs all four setups", NOT_MEASURED)
    base = tr[CONT]["train_wall_s"]
    slow = {s: tr[s]["train_wall_s"] / base - 1.0 for s in SLOWDOWN}
    text = "; ".join(f"{s} {slow[s]:+.0%}" for s in SLOWDOWN) + " (training wall-clock)"
    ok = all(abs(slow[s] - SLOWDOWN[s]) <= SLOWDOWN_TOL for s in SLOWDOWN)
    test = f"each slowdown within {SLOWDOWN_TOL:.0%} of the paper's"
    phases = _setup_phases(data.get("units", {}))
    if not ok and CONT in phases:  # which phases of the units carry the slowdown
        base_p = phases[CONT]
        why = []
        for s in SLOWDOWN:
            if s in phases:
                parts = [
                    f"{k} {phases[s][k] / base_p[k] - 1:+.0%}"
                    for k in ("episodes", "evaluations", "checkpoints")
                    if base_p.get(k) and k in phases[s]
                ]
                why.append(f"{s}: " + ", ".join(parts))
        if why:
            text += "; why, by phase (summed over the setup's units) against continuous: "
            text += "; ".join(why)
    return _row(claim, text, HOLDS if ok else FAILS, test)


def _setup_phases(units: dict) -> dict:
    """{setup: {phase: seconds summed over its training units}} from the report's units
    ('train-<setup>' or 'train-<setup>-g<k>', those that recorded their phases)."""
    out: dict = {}
    for name, u in units.items():
        if not name.startswith("train-") or "phases_s" not in u:
            continue
        setup = name.removeprefix("train-").split("-g")[0]
        for k, v in u["phases_s"].items():
            out.setdefault(setup, {}).setdefault(k, 0.0)
            out[setup][k] += float(v)
    return out


def option_setups_centred(data):
    claim = "Option setups stay centred in their lane (almost no deviation from the centre)"
    setups = [s for s in OPTION_SETUPS if s in data["training"]]
    if not setups or CONT not in data["training"]:
        return _row(claim, "needs the continuous setup and an option setup", NOT_MEASURED)
    off = {
        s: float(np.nanmean(_density_means(data, s, "centre_offset")[1])) for s in data["training"]
    }
    text = "; ".join(f"{s} {off[s]:.3f} m" for s in off) + " (mean over the test densities)"
    ok = all(off[s] <= CENTRED_M and off[s] < off[CONT] for s in setups)
    test = f"each option setup below {CENTRED_M} m and below continuous"
    return _row(claim, text, HOLDS if ok else FAILS, test)


def right_lane_falls(data):
    claim = "Continuous and hybrid use the right lane less in denser traffic"
    if not {CONT, HYB} <= set(data["training"]):
        return _row(claim, "needs the continuous and hybrid setups", NOT_MEASURED)
    slopes = {}
    for s in (CONT, HYB):
        x, y = _density_means(data, s, "right_lane_share")
        ok = np.isfinite(y)
        slopes[s] = float(np.polyfit(x[ok], y[ok], 1)[0]) if ok.sum() >= 2 else float("nan")
    text = "; ".join(f"{s} {1000 * v:+.1f} %-points per 10 veh/km/lane" for s, v in slopes.items())
    test = "least-squares slope of the right-lane share against density < 0 for both"
    return _row(claim, text, HOLDS if all(v < 0 for v in slopes.values()) else FAILS, test)


def velocity_profiles(data):
    claim = (
        "On the overtaking benchmark hybrid has the smoothest velocity; single and combined "
        "options show discrete jumps"
    )
    te, tr = data["tests"], data["training"]
    if not {HYB, OPT, COMB} <= set(tr):
        return _row(claim, "needs the hybrid, options and combined setups", NOT_MEASURED)
    rms, jumps, split = {}, {}, {}
    for s in tr:
        o = te[s]["overtaking"]
        v = np.asarray(o["v"], np.float64)
        t = np.asarray(o["t"], np.float64)
        dt = float(np.median(np.diff(t))) if t.size > 1 else 0.1
        da = np.diff(v, 2) / dt  # change of the acceleration per step (m/s^2)
        jerk = da / dt
        rms[s] = float(np.sqrt(np.mean(jerk**2))) if da.size else float("nan")
        jumps[s] = int((np.abs(da) > JUMP_MS2).sum())
        # where the jerk is: while the ego moves sideways (a lane change) or not
        lat = np.abs(np.diff(np.asarray(o["d"], np.float64))) / dt  # (T - 1,) m/s
        side = np.maximum(lat[:-1], lat[1:]) > LATERAL_MS  # (T - 2,) like da
        split[s] = [
            float(np.sqrt(np.mean(jerk[m] ** 2))) if m.any() else 0.0 for m in (side, ~side)
        ]
        split[s].append(int((np.abs(da[side]) > JUMP_MS2).sum()))
    text = "; ".join(f"{s}: RMS jerk {rms[s]:.2f} m/s^3, {jumps[s]} jumps" for s in tr)
    smoothest = min(rms, key=rms.get)
    ok = smoothest == HYB and jumps[OPT] > 0 and jumps[COMB] > 0
    test = (
        "hybrid has the lowest RMS jerk of the speed; options and combined each at least one "
        f"step where the acceleration changes by > {JUMP_MS2} m/s^2"
    )
    if not ok:
        why = [
            f"{s} {a:.2f} / {b:.2f} m/s^3 ({n} of its jumps moving sideways)"
            for s, (a, b, n) in split.items()
        ]
        text += (
            f"; why: {smoothest} is smoothest; RMS jerk while the ego moves sideways faster "
            f"than {LATERAL_MS} m/s / otherwise: " + "; ".join(why)
        )
    return _row(claim, text, HOLDS if ok else FAILS, test)


CHECKS = (
    no_crashes,
    hybrid_best,
    convergence,
    beats_idm,
    high_density_best,
    lane_changes,
    combined_speed_change,
    wall_clock,
    option_setups_centred,
    right_lane_falls,
    velocity_profiles,
)


def claims(data: dict) -> list[dict]:
    """One row per claim of the paper, in the order of the issue (none left out)."""
    return [check(data) for check in CHECKS]
