"""The paper's claims beside our measurements: holds / does not hold / not measured.

Each check reads the report's data (`report.collect`) and returns one row
{claim, measured, verdict}. The thresholds that turn the paper's words into tests:
  converged: the mean evaluation curve over seeds first comes within 10 % of its total
    rise of its level over the last third of training; "about 2e5" is <= 3e5, and the
    budget must reach 3e5 steps per seed to tell. Not the EMA (0.1) of the figures: its
    lag is ~1/alpha evaluations, so it would date convergence by the evaluation interval
    (with the paper's every 10 episodes, ~5e5 steps late);
  "about 5 s with little spread, no overshoot": mean in [4, 6] s, std <= 0.5 s, largest
    overshoot <= 0.1 m, for every option setup; "more variable": the continuous setup's std
    of lane-change times above every option setup's;
  "a measurable share": >= 1 % of the steps with a lane-change option active.
"""

from __future__ import annotations

import numpy as np

HOLDS, FAILS, NOT_MEASURED = "holds", "does not hold", "not measured"
OPTION_SETUPS = ("options", "combined", "hybrid")
CONVERGED_BY, MIN_STEPS_TO_TELL = 3e5, 3e5


def _row(claim, measured, verdict):
    return {"claim": claim, "measured": measured, "verdict": verdict}


def convergence_step(env_steps, curves, alpha: float = 1.0) -> float:
    """First step at which the mean curve (EMA-smoothed if alpha < 1) is within 10 % of its
    rise of its level over the last third."""
    from optdrive.experiments.metrics import ema

    y = ema(np.mean(np.asarray(curves, np.float64), axis=0), alpha)
    n = len(y)
    level = y[-max(n // 3, 1) :].mean()
    tol = 0.1 * abs(level - y[0])
    hit = np.flatnonzero(y >= level - tol)
    return float(env_steps[hit[0]]) if hit.size else float("nan")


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
    )


def hybrid_best(data):
    claim = "Hybrid options best in evaluation reward, with the lowest spread across seeds"
    tr = data["training"]
    if "hybrid" not in tr or len(tr) < 2:
        return _row(claim, "needs the hybrid setup and another one", NOT_MEASURED)
    score = {s: float(np.mean(t["final_scores"])) for s, t in tr.items()}
    spread = {s: float(np.ptp(t["final_scores"])) for s, t in tr.items()}
    text = "; ".join(f"{s} {score[s]:.3f} (spread {spread[s]:.3f})" for s in tr)
    if min(len(t["final_scores"]) for t in tr.values()) < 2:
        return _row(claim, text + " (one seed: no spread)", NOT_MEASURED)
    ok = max(score, key=score.get) == "hybrid" and min(spread, key=spread.get) == "hybrid"
    return _row(claim, "mean reward after 2/3 of training: " + text, HOLDS if ok else FAILS)


def convergence(data):
    claim = "Continuous and hybrid converge by about 2e5 steps; single options slower"
    tr = data["training"]
    if not {"continuous", "hybrid", "options"} <= set(tr):
        return _row(claim, "needs the continuous, hybrid and options setups", NOT_MEASURED)
    conv = {s: convergence_step(t["env_steps"], t["reward_mean"]) for s, t in tr.items()}
    text = "; ".join(f"{s} {conv[s]:.3g}" for s in tr) + " steps"
    total = tr["hybrid"]["env_steps"][-1]
    if total < MIN_STEPS_TO_TELL:
        return _row(claim, f"{text}; training stopped at {total:.3g} steps per seed", NOT_MEASURED)
    fast = max(conv["continuous"], conv["hybrid"])
    ok = fast <= CONVERGED_BY and conv["options"] > fast
    return _row(claim, text, HOLDS if ok else FAILS)


def beats_idm(data):
    claim = "Every learned policy beats IDM/MOBIL at every density"
    te = data["tests"]
    idm = np.asarray(te["idm"]["density"]["reward_mean"]["mean"], np.float64)
    dens = te["idm"]["density"]["densities"]
    worst, wins, total = np.inf, 0, 0
    for s in data["training"]:
        r = np.asarray(te[s]["density"]["reward_mean"]["mean"], np.float64)
        margin = r - idm
        wins += int((margin > 0).sum())
        total += margin.size
        worst = min(worst, float(margin.min()))
    if total == 0:
        return _row(claim, "no learned policy", NOT_MEASURED)
    text = (
        f"{wins} of {total} (policy, density) pairs at densities {list(dens)}; "
        f"smallest margin {worst:+.3f}"
    )
    return _row(claim, text, HOLDS if wins == total else FAILS)


def lane_changes(data):
    claim = (
        "Option policies change lanes in about 5 s with little spread and no overshoot; "
        "the continuous baseline is more variable"
    )
    te = data["tests"]
    parts, ok, missing = [], True, []
    stds = {}
    for s in (*OPTION_SETUPS, "continuous"):
        if s not in data["training"]:
            continue
        lc = te[s]["lane_changes"]
        if lc["count"] == 0:
            missing.append(s)
            continue
        t, o = lc["time"], lc["overshoot"]
        stds[s] = t["std"]
        parts.append(
            f"{s}: {lc['count']} changes, {t['mean']:.2f} +- {t['std']:.2f} s, "
            f"overshoot <= {o['max']:.2f} m"
        )
        if s in OPTION_SETUPS:
            ok &= 4.0 <= t["mean"] <= 6.0 and t["std"] <= 0.5 and o["max"] <= 0.1
    text = "; ".join(parts) or "no lane changes"
    if missing or "continuous" not in stds or not set(OPTION_SETUPS) & set(stds):
        why = f" (no lane changes: {', '.join(missing)})" if missing else ""
        return _row(claim, text + why, NOT_MEASURED)
    ok &= all(stds["continuous"] > stds[s] for s in OPTION_SETUPS if s in stds)
    return _row(claim, text, HOLDS if ok else FAILS)


def combined_speed_change(data):
    claim = "The combined policy changes speed during lane changes a measurable share of the time"
    if "combined" not in data["training"]:
        return _row(claim, "needs the combined setup", NOT_MEASURED)
    share = data["tests"]["combined"]["speed_change_share"]
    if share is None or not np.isfinite(share):
        return _row(claim, "the combined policy changed no lanes", NOT_MEASURED)
    return _row(
        claim,
        f"{100 * share:.1f} % of its lane-change steps have a velocity change option active",
        HOLDS if share >= 0.01 else FAILS,
    )


CHECKS = (no_crashes, hybrid_best, convergence, beats_idm, lane_changes, combined_speed_change)


def claims(data: dict) -> list[dict]:
    """One row per claim of the paper, in the order of the issue (none left out)."""
    return [check(data) for check in CHECKS]
