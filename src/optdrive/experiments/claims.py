"""The paper's claims beside our measurements: holds / does not hold / not measured
(and, over all seeds, inconclusive at this budget).

Each check reads the report's data (`report.collect`) and returns one row {claim, paper,
measured, verdict, test}: `paper` quotes the sentence of the paper the row reads, verbatim
from its LaTeX source (`PAPER`; "[...]" joins sentences); `test` says in words what turns
that sentence into a verdict; a failing row adds, after "why", the measurements that say
why it fails (which reward terms, which phases, where the jerk is).

How each threshold was set: each is a reading of the words of the row's sentence, not
of where a measurement falls, and none may be moved to make a row hold or fail.
- Carried from earlier versions of this module (their history is in git), each a
  reading of its sentence: "no crashes": zero ego collisions; "higher average reward and lower
  variance between the repeated experiments": the highest mean over seeds and the
  smallest max - min over seeds (the paper's figure shows min-max bands); "approximately
  2e5 training timesteps": settled by CONVERGED_BY (PLATEAU_TOL, PLATEAU_TAIL say what
  settled means); "outperform the IDM/MOBIL policy in all circumstances": a higher mean
  reward at every test density; "at higher traffic densities [...] not seen during
  training": the test densities above the training range; "takes around 5 s": a mean in
  [4, 6] s, "almost constant": a std of at most 0.5 s (a tenth of 5 s), "without any
  overshoot": at most 0.1 m, "highly variable" (continuous): a larger std than each option
  setup; "roughly 10 % / 20 % / 30 %": within SLOWDOWN_TOL; "almost no deviation from lane
  center": below CENTRED_M; "discrete jumps": JUMP_MS2; "the smoothest velocity": the
  lowest RMS jerk.
- Set in issue 39 from the sentence alone, before the row was recomputed:
  - SPEED_CHANGE_BAND, for "[it] actively chooses to alter the vehicle's velocity during
    lane changes ~50 % of the time": "~50 %" is a round figure, so read as a share that
    a writer would round to one half rather than to the neighbouring simple fractions (a
    third, two thirds): nearer 1/2 than either, [5/12, 7/12] = [41.7 %, 58.3 %]. A tighter
    reading (rounded to the nearest 10 %: 45-55 %) is possible; the looser one is taken
    so that the row does not fail on a reading the sentence does not force. The old test
    (>= 1 %) read "a measurable share", which the sentence does not say.
  - The right-lane row, for "In more dense traffic conditions, the rightmost (slower)
    lane is used less frequently by [continuous and hybrid]. This confirms their slight
    outperformance compared to other approaches in more congested traffic situations":
    "less frequently" is comparative, against the other approaches (a fall with density
    that every policy shows would confirm nothing about them), and "more dense" /
    "more congested" are the densities of the outperformance row, those above the
    training range. So: the mean right-lane share over the test densities above the
    training range, continuous and hybrid each below options and combined. The old test
    (a negative slope for continuous and hybrid) is true of every policy here.
  - The training range has two ends (`training_range`): a test density inside it lies
    between density_min and density_max, so density 1 is outside a 3-8 range (the
    hybrid-best row's "why" had called it inside, checking the upper end only).

Over all seeds (issue 39, point 1). Where the report data has every seed's tests
(data["seeds"], from `optdrive test-seeds DIR`: experiments/seeds.py), each row also gets:
- "verdict": the verdict over all seeds, one of HOLDS, FAILS, INCONCLUSIVE ("inconclusive
  at this budget") or NOT_MEASURED; "verdict_paper": the verdict of the paper's procedure
  (the row's `measured`: the selected policy of each setup for the test rows, the point
  values over the seeds for the training rows), as the row had it without seeds data;
- "uncertainty": {method, n_seeds ({setup: n}), n_episodes (test episodes behind each
  per-seed value), level, resamples, rng_seed, values [{name, mean, interval}] (per-setup
  means over seeds), parts [{test, mean, interval, verdict}] (what the claim needs, each
  a margin judged by its interval), text (what the report shows)}; a row with no interval
  says why ("why").
Without seeds data the rows are as before (no "uncertainty", "verdict" the paper's
procedure's). Methods: a percentile bootstrap over seeds, RESAMPLES resamples from a
fixed RNG (`Resampler`), numpy only. Setups are independent trainings, so a comparison
between setups resamples each setup's seeds on its own (every seed drives the same test
episodes, so the intervals are conditional on them); a comparison against IDM/MOBIL is
paired: per seed the mean over the common episodes of policy - IDM/MOBIL, then the
bootstrap over seeds. The lane-change times pool each resample's seeds' changes (a cluster
bootstrap). A part "a > b" holds where its whole interval is above 0, does not hold where
it is at or below 0, and is inconclusive where it straddles 0 (`judge`; "a <= t": holds at
or below t); a band [a, b] holds where the interval lies inside it, does not hold where
it is disjoint from it (`judge_band`); a claim of several parts holds where all hold and
does not hold where any does not (`combine`). No interval: a count (no crashes: with none
in n episodes the rule of three bounds the per-episode collision probability below 3 / n),
a maximum (the largest overshoot), one wall-clock per seed group (the slowdowns).
"""

from __future__ import annotations

import numpy as np

from optdrive.options.modes import COMBINED, CONTINUOUS, HYBRID, OPTIONS
from optdrive.rollout.metrics import COSTS

# the setups the paper's sentences name, by their registered modes
CONT, OPT, COMB, HYB = (m.name for m in (CONTINUOUS, OPTIONS, COMBINED, HYBRID))
HOLDS, FAILS, NOT_MEASURED = "holds", "does not hold", "not measured"
INCONCLUSIVE = "inconclusive at this budget"
"""Over all seeds: the interval straddles what the claim needs (`judge`)."""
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
SPEED_CHANGE_BAND = (5 / 12, 7 / 12)
"""'~50 % of the time': nearer one half than a third or two thirds (module docstring)."""
LEVEL = 0.95
"""The intervals' coverage: percentile bootstrap, 2.5 % and 97.5 % quantiles."""
RESAMPLES = 10_000
BOOTSTRAP_SEED = 39
"""The bootstrap's fixed RNG seed (issue 39): a redraw gives the same intervals."""

PAPER = {
    "no_crashes": r"Finally, it should be stressed that all trained policies are completely "
    r"safe and cause no crashes (in the used simulation environment) both during training "
    r"and evaluation.",
    "hybrid_best": r"It is clear the hybrid options approach outperforms the other policies, "
    r"as it has both a higher average reward and lower variance between the different "
    r"repeated experiments.",
    "convergence": r"Both the continuous and hybrid policies quickly converge, after "
    r"approximately \num{2e5} training timesteps, whereas the single options approach "
    r"converges much more slowly and might not have fully converged yet at the end of "
    r"training.",
    "beats_idm": r"Overall, all policies have very comparable performances and outperform "
    r"the IDM/MOBIL policy in all circumstances.",
    "high_density_best": r"The baseline policy over continuous actions and policy over "
    r"hybrid options seem to outperform the other policies at higher traffic densities "
    r"(more congestion), not seen during training.",
    "lane_changes": r"By using constrained option policies for lateral control, we obtain "
    r"better alignment within the lane and much more desirable lane change manoeuvres, with "
    r"more gradual transitions and without any overshoot. [...] In particular, the lane "
    r"change time is almost constant and takes around "
    r"$\qty{5}{s}$, complying with the intended comfort constraints. In contrast, the "
    r"baseline policy over continuous actions exhibits highly variable lane change times, "
    r"with lane change manoeuvres that are often too abrupt.",
    "combined_speed_change": r"For example, we can observe that the policy over combined "
    r"options effectively uses the flexibility of combining longitudinal and lateral "
    r"manoeuvres, as it actively chooses to alter the vehicle's velocity during lane "
    r"changes $\sim 50\%$ of the time.",
    "wall_clock": r"Our implementations of the hierarchical approaches seem to be roughly "
    r"$10\%$ (single), $20\%$ (combined) and $30\%$ (hybrid) slower on average, although "
    r"further optimizations could potentially accelerate training.",
    "option_setups_centred": r"Finally, due to the use of constrained options for lateral "
    r"control, the hierarchical setups achieve better alignment within the lane with "
    r"almost no deviation from lane center.",
    "right_lane_less": r"In more dense traffic conditions, the rightmost (slower) lane is "
    r"used less frequently by the baseline policy over continuous actions and master "
    r"policy over hybrid options. This confirms their slight outperformance compared to "
    r"other approaches in more congested traffic situations.",
    "velocity_profiles": r"The velocity profiles for the policies over single and combined "
    r"options are less smooth and contain some \sq{discrete jumps}, reducing passenger "
    r"comfort. [...] Overall the policy over hybrid options scores the best, with the "
    r"smoothest velocity and position profiles on this overtaking benchmark.",
}
"""The paper's sentences each check reads, verbatim from its LaTeX source (by check)."""


def _row(claim, measured, verdict, test=""):
    return {"claim": claim, "measured": measured, "verdict": verdict, "test": test}


def training_range(data) -> tuple[float | None, float | None, str]:
    """(density_min, density_max, where they came from) of the run's training traffic
    (vehicles / km / lane): the report's train_density_min / train_density_max; for an
    archived results.json written before train_density_min, its training config
    (sweep.train.env); an end found in neither is None (unknown), never a default."""
    env = data.get("sweep", {}).get("train", {})
    env = env.get("env", env)  # configs from before the env section kept the fields flat
    ends, src = [], []
    for end in ("min", "max"):
        if data.get(f"train_density_{end}") is not None:
            ends.append(float(data[f"train_density_{end}"]))
            src.append(f"train_density_{end}")
        elif env.get(f"density_{end}") is not None:
            ends.append(float(env[f"density_{end}"]))
            src.append(f"sweep.train.env.density_{end}")
        else:
            ends.append(None)
            src.append(f"density_{end} unknown")
    return ends[0], ends[1], ", ".join(src)


def _range_text(lo, hi) -> str:
    return f"[{'?' if lo is None else f'{lo:g}'}, {'?' if hi is None else f'{hi:g}'}]"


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
            te = data["tests"]
            lo, hi, src = training_range(data)
            if best in te and HYB in te and (lo is None or hi is None):
                why.append(
                    f"the training range is {_range_text(lo, hi)} ({src}): no comparison "
                    "at the test densities inside it"
                )
            elif best in te and HYB in te:
                dens = np.asarray(te[HYB]["density"]["densities"], np.float64)
                inside = np.flatnonzero((dens >= lo) & (dens <= hi))
                if inside.size:
                    mine, other = te[HYB]["density"], te[best]["density"]
                    diff = np.mean(
                        np.asarray(mine["reward_mean"]["mean"], np.float64)[inside]
                        - np.asarray(other["reward_mean"]["mean"], np.float64)[inside]
                    )
                    why.append(
                        f"the selected hybrid policy against the selected {best} at the test "
                        f"densities inside the training range {_range_text(lo, hi)}, "
                        f"{dens[inside].tolist()}: "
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
    claim = "The combined policy alters its speed during lane changes about half of the time"
    lo, hi = SPEED_CHANGE_BAND
    test = (
        f"the share of its lane-change-option steps with a velocity-change option active "
        f"lies in [{lo:.1%}, {hi:.1%}]: '~50 %' read as nearer one half than a third or two "
        "thirds"
    )
    if COMB not in data["training"]:
        return _row(claim, "needs the combined setup", NOT_MEASURED, test)
    share = data["tests"][COMB]["speed_change_share"]
    if share is None or not np.isfinite(share):
        return _row(claim, "the combined policy changed no lanes", NOT_MEASURED, test)
    ok = lo <= share <= hi
    text = f"{share:.1%} of its lane-change steps have a velocity-change option active"
    if not ok:  # the rest of its lane-change steps: a longitudinal option holding the speed
        side = "below" if share < lo else "above"
        text += (
            f"; why: {side} the band; in the other {1 - share:.1%} its longitudinal option "
            "holds the speed (maintain or emergency)"
        )
    return _row(claim, text, HOLDS if ok else FAILS, test)


def _density_means(data, setup, metric):
    d = data["tests"][setup]["density"]
    return np.asarray(d["densities"], np.float64), np.asarray(d[metric]["mean"], np.float64)


def high_density_best(data):
    claim = "Continuous and hybrid outperform the other policies at densities not seen in training"
    need = {CONT, HYB, OPT, COMB}
    if not need <= set(data["training"]):
        return _row(claim, "needs all four setups", NOT_MEASURED)
    _, top, src = training_range(data)
    dens, _ = _density_means(data, HYB, "reward_mean")
    test = f"mean reward over the test densities above the training range (> {top}): "
    test += "continuous and hybrid each above options and combined"
    if top is None:
        return _row(claim, f"the training range's upper end is unknown ({src})", NOT_MEASURED, test)
    sel = dens > top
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


def right_lane_less(data):
    claim = (
        "In denser traffic continuous and hybrid use the right lane less than options and combined"
    )
    need = (CONT, HYB, OPT, COMB)
    _, top, src = training_range(data)
    test = (
        f"mean right-lane share over the test densities above the training range (> {top}): "
        "continuous and hybrid each below options and combined"
    )
    if not set(need) <= set(data["training"]):
        return _row(claim, "needs all four setups", NOT_MEASURED, test)
    if top is None:
        return _row(claim, f"the training range's upper end is unknown ({src})", NOT_MEASURED, test)
    dens, _ = _density_means(data, HYB, "right_lane_share")
    sel = dens > top
    if not sel.any():
        return _row(claim, "no test density above the training range", NOT_MEASURED, test)
    share, slope = {}, {}
    for s in need:
        x, y = _density_means(data, s, "right_lane_share")
        share[s] = float(np.nanmean(y[sel])) if np.isfinite(y[sel]).any() else float("nan")
        ok = np.isfinite(y)
        slope[s] = float(np.polyfit(x[ok], y[ok], 1)[0]) if ok.sum() >= 2 else float("nan")
    text = "; ".join(f"{s} {share[s]:.3f}" for s in need) + f" at {dens[sel].tolist()}"
    text += " (slope over all test densities, %-points per 10 veh/km/lane: "
    text += ", ".join(f"{s} {1000 * slope[s]:+.1f}" for s in need) + ")"
    ok = max(share[CONT], share[HYB]) < min(share[OPT], share[COMB])  # False on a NaN
    if not ok:
        why = [
            f"{a} {share[a]:.3f} is not below {b} {share[b]:.3f}"
            for a in (CONT, HYB)
            for b in (OPT, COMB)
            if not share[a] < share[b]
        ]
        text += "; why: " + "; ".join(why)
    return _row(claim, text, HOLDS if ok else FAILS, test)


def overtaking_jerk(o: dict) -> tuple[float, int, list]:
    """(RMS jerk of the speed (m/s^3), discrete jumps, [RMS jerk while moving sideways,
    otherwise, jumps while moving sideways]) of an overtaking trace {t, v, d}."""
    v = np.asarray(o["v"], np.float64)
    t = np.asarray(o["t"], np.float64)
    dt = float(np.median(np.diff(t))) if t.size > 1 else 0.1
    da = np.diff(v, 2) / dt  # change of the acceleration per step (m/s^2)
    jerk = da / dt
    rms = float(np.sqrt(np.mean(jerk**2))) if da.size else float("nan")
    jumps = int((np.abs(da) > JUMP_MS2).sum())
    # where the jerk is: while the ego moves sideways (a lane change) or not
    lat = np.abs(np.diff(np.asarray(o["d"], np.float64))) / dt  # (T - 1,) m/s
    side = np.maximum(lat[:-1], lat[1:]) > LATERAL_MS  # (T - 2,) like da
    split = [float(np.sqrt(np.mean(jerk[m] ** 2))) if m.any() else 0.0 for m in (side, ~side)]
    split.append(int((np.abs(da[side]) > JUMP_MS2).sum()))
    return rms, jumps, split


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
        rms[s], jumps[s], split[s] = overtaking_jerk(te[s]["overtaking"])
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
    right_lane_less,
    velocity_profiles,
)


# -- every claim over all seeds: intervals and three verdicts ------------------------------
def interval(samples, level: float = LEVEL) -> list[float]:
    """The percentile interval [lo, hi] of bootstrap samples (NaNs dropped; +-inf kept:
    a statistic that can be 'never', such as a convergence step, is read without
    interpolating across an infinity)."""
    x = np.asarray(samples, np.float64).ravel()
    x = x[~np.isnan(x)]
    if x.size == 0:
        return [float("nan"), float("nan")]
    a = (1.0 - level) / 2.0
    method = "linear" if np.isfinite(x).all() else "inverted_cdf"
    lo, hi = np.quantile(x, [a, 1.0 - a], method=method)
    return [float(lo), float(hi)]


def judge(ci, strict: bool = True) -> str:
    """The three-way verdict on a claim 'margin > 0' (strict) or 'margin >= 0' from the
    margin's interval: holds where the whole interval supports it, does not hold where
    the whole interval contradicts it, inconclusive where it straddles the boundary."""
    lo, hi = ci
    if np.isnan(lo) or np.isnan(hi):
        return NOT_MEASURED
    if (lo > 0) if strict else (lo >= 0):
        return HOLDS
    if (hi <= 0) if strict else (hi < 0):
        return FAILS
    return INCONCLUSIVE


def judge_band(ci, band) -> str:
    """Three ways for a claim 'the value lies in band [a, b]' from the value's interval:
    inside the band holds, disjoint from it does not hold, overlapping its edge is
    inconclusive."""
    lo, hi = ci
    a, b = band
    if np.isnan(lo) or np.isnan(hi):
        return NOT_MEASURED
    if a <= lo and hi <= b:
        return HOLDS
    if hi < a or lo > b:
        return FAILS
    return INCONCLUSIVE


def combine(verdicts) -> str:
    """A claim made of parts that must all hold: does not hold if any part does not,
    holds if every part holds, not measured if a part is not (and none fails),
    inconclusive otherwise."""
    v = list(verdicts)
    if not v:
        return NOT_MEASURED
    if FAILS in v:
        return FAILS
    if all(x == HOLDS for x in v):
        return HOLDS
    return NOT_MEASURED if NOT_MEASURED in v else INCONCLUSIVE


class Resampler:
    """Percentile-bootstrap resamples over seeds, numpy only: for each sample (a setup's
    seeds, by key) one (RESAMPLES, n) draw of seed indices with replacement from a
    generator seeded by (BOOTSTRAP_SEED, key, n), so an interval is the same at every
    call and in any order, two setups are resampled independently, and every statistic
    of one setup uses the same resampled seed sets."""

    def __init__(self, resamples: int = RESAMPLES, seed: int = BOOTSTRAP_SEED):
        self.resamples, self.seed, self._idx = resamples, seed, {}

    def indices(self, key: str, n: int) -> np.ndarray:
        if (key, n) not in self._idx:
            import zlib

            rng = np.random.default_rng([self.seed, zlib.crc32(key.encode()), n])
            self._idx[key, n] = rng.integers(0, n, (self.resamples, n))
        return self._idx[key, n]

    def apply(self, key: str, x, fn=np.mean) -> np.ndarray:
        """fn over the seed axis of each resample of x (n, ...): (RESAMPLES, ...)."""
        x = np.asarray(x, np.float64)
        return fn(x[self.indices(key, len(x))], axis=1)


def bootstrap_mean(x, key: str = "x", resampler: Resampler | None = None):
    """(mean over seeds, its 95 % percentile-bootstrap interval) of per-seed values x."""
    x = np.asarray(x, np.float64)
    r = resampler or Resampler()
    return float(np.mean(x)), interval(r.apply(key, x))


def bootstrap_diff(a, b, keys=("a", "b"), resampler: Resampler | None = None):
    """(mean(a) - mean(b), its interval): a and b, the per-seed values of two setups
    (independent trainings), each resampled over its own seeds."""
    r = resampler or Resampler()
    a, b = np.asarray(a, np.float64), np.asarray(b, np.float64)
    diff = r.apply(keys[0], a) - r.apply(keys[1], b)
    return float(a.mean() - b.mean()), interval(diff)


def paired_differences(policy, reference) -> np.ndarray:
    """Per seed the mean over the common episodes of policy - reference: policy (S, E),
    reference (E,) (IDM/MOBIL on the same episode keys); an episode missing (NaN) in
    either is not common."""
    d = np.asarray(policy, np.float64) - np.asarray(reference, np.float64)[None]
    return np.nanmean(d, axis=-1)


def _g(x, fmt: str) -> str:
    if x is None or np.isnan(x):
        return "n/a"
    if np.isinf(x):
        return "never" if x > 0 else "-never"
    return format(x, fmt)


def _ci_text(mean, ci, fmt) -> str:
    return f"{_g(mean, fmt)} [{_g(ci[0], fmt)}, {_g(ci[1], fmt)}]"


def _value(name: str, mean, ci, fmt: str = ".3f") -> dict:
    return {"name": name, "mean": mean, "interval": ci, "text": f"{name} {_ci_text(mean, ci, fmt)}"}


def _part(test: str, mean, ci, verdict: str, fmt: str = "+.3f") -> dict:
    text = f"{test}: {_ci_text(mean, ci, fmt) if ci is not None else _g(mean, fmt)} ({verdict})"
    return {"test": test, "mean": mean, "interval": ci, "verdict": verdict, "text": text}


def _uncertainty(method, n_seeds, n_episodes, values=(), parts=(), text=None, **extra) -> dict:
    u = {
        "method": method,
        "n_seeds": n_seeds,
        "n_episodes": n_episodes,
        "level": LEVEL,
        "resamples": RESAMPLES,
        "rng_seed": BOOTSTRAP_SEED,
        "values": list(values),
        "parts": list(parts),
        **extra,
    }
    if text is None:
        text = "; ".join([v["text"] for v in u["values"]] + [p["text"] for p in u["parts"]])
    u["text"] = text
    return u


def _per_seed(seeds: dict, setup: str, get) -> np.ndarray:
    return np.asarray([get(x) for x in seeds[setup]["seeds"]], np.float64)


def _not_measured(why: str) -> tuple[str, dict]:
    return NOT_MEASURED, {"method": "none", "why": why, "text": why}


UNPAIRED = (
    f"percentile bootstrap over seeds ({RESAMPLES:,} resamples, RNG seed {BOOTSTRAP_SEED}), "
    "each setup's seeds resampled on their own (setups are independent trainings); every "
    "seed is tested on the same episodes, so the intervals are conditional on them"
)
PAIRED = (
    "paired: per seed the mean over the common test episodes (the same keys) of policy - "
    f"IDM/MOBIL, then a percentile bootstrap over seeds ({RESAMPLES:,} resamples, RNG seed "
    f"{BOOTSTRAP_SEED}); one interval per (policy, density), not adjusted for their number"
)


def _setups(data, seeds, need) -> str | None:
    missing = [s for s in need if s not in data["training"] or s not in seeds]
    return f"no seeds data for {', '.join(missing)}" if missing else None


def _episodes(seeds, setup) -> int:
    return int(seeds[setup]["episodes"])


def u_no_crashes(data, seeds, row):
    tr = data["training"]
    setups = [s for s in tr if s in seeds]
    counts = {s: int(_per_seed(seeds, s, lambda x: x["test_collisions"]).sum()) for s in setups}
    n = int(sum(x["test_episodes"] for s in setups for x in seeds[s]["seeds"]))
    n_tr = sum(t["train_collisions"] + t["eval_collisions"] for t in tr.values())
    total = n_tr + sum(counts.values())
    missing = [s for s in tr if s not in seeds]
    verdict = FAILS if total else (NOT_MEASURED if missing or not n else HOLDS)
    text = "ego collisions in every seed's tests: " + ", ".join(
        f"{s} {c}" for s, c in counts.items()
    )
    text += f" in {n} test episodes"
    bound = 3.0 / n if n and total == 0 else None
    if bound is not None:
        text += f"; none: the per-episode collision probability is below {bound:.1e} at 95 %"
    method = (
        "a count over every seed's test episodes and, as in the paper's procedure, every "
        "training and evaluation episode: no interval (one collision anywhere contradicts "
        "the claim); with none in n test episodes, the rule of three bounds the per-episode "
        "collision probability below 3 / n at 95 %"
    )
    n_seeds = {s: seeds[s]["n_seeds"] for s in setups}
    return verdict, _uncertainty(method, n_seeds, n, text=text, upper_95=bound)


def u_hybrid_best(data, seeds, row):
    tr = data["training"]
    if HYB not in tr or len(tr) < 2:
        return _not_measured("needs the hybrid setup and another one")
    fs = {s: np.asarray(t["final_scores"], np.float64) for s, t in tr.items()}
    if min(x.size for x in fs.values()) < 2:
        return _not_measured("one seed: no interval")
    r = Resampler()
    values = [_value(s, *bootstrap_mean(fs[s], s, r)) for s in tr]
    parts = []
    for s in tr:
        if s == HYB:
            continue
        m, ci = bootstrap_diff(fs[HYB], fs[s], (HYB, s), r)
        parts.append(_part(f"hybrid - {s} mean", m, ci, judge(ci)))
    for s in tr:
        if s == HYB:
            continue
        sd = r.apply(s, fs[s], _std) - r.apply(HYB, fs[HYB], _std)
        m = float(np.std(fs[s], ddof=1) - np.std(fs[HYB], ddof=1))
        ci = interval(sd)
        parts.append(_part(f"{s} - hybrid std over seeds", m, ci, judge(ci)))
    train = data.get("sweep", {}).get("train", {})
    start = np.ceil(2 / 3 * train.get("episodes", np.inf) - 1e-9)
    late = sum(e >= start for e in next(iter(tr.values())).get("episodes", []))
    method = (
        f"{UNPAIRED}; per seed its mean evaluation reward after 2/3 of training (the "
        "paper's procedure reads the same numbers); the spread as the standard deviation "
        "over seeds (ddof 1), since a resample's max - min can never exceed the sample's, "
        "so the max - min of the paper's procedure has no bootstrap interval"
    )
    n_ep = int(late * train.get("eval_episodes", 0)) or None
    n_seeds = {s: int(fs[s].size) for s in tr}
    return combine(p["verdict"] for p in parts), _uncertainty(method, n_seeds, n_ep, values, parts)


def _std(x, axis):
    return np.std(x, axis=axis, ddof=1)


def convergence_steps(env_steps, curves) -> np.ndarray:
    """`convergence_step` (alpha = 1) of each row of `curves` (B, K) at once: (B,), NaN
    where a curve never settles."""
    x = np.asarray(env_steps, np.float64)
    y = np.asarray(curves, np.float64)
    tol = PLATEAU_TOL * np.maximum(y.max(axis=1) - y[:, 0], 1e-9)
    out = np.full(len(y), np.nan)
    for i in range(y.shape[1]):
        if x[-1] - x[i] < PLATEAU_TAIL:
            break
        seg = y[:, i:]
        ok = np.all(np.abs(seg - seg.mean(axis=1, keepdims=True)) <= tol[:, None], axis=1)
        out[np.isnan(out) & ok] = x[i]
    return out


def u_convergence(data, seeds, row):
    tr = data["training"]
    if not {CONT, HYB, OPT} <= set(tr):
        return _not_measured("needs the continuous, hybrid and options setups")
    if row["verdict"] == NOT_MEASURED:
        return _not_measured("not measured by the paper's procedure either ('measured' says why)")
    r = Resampler()
    conv, boot = {}, {}
    for s in (CONT, HYB, OPT):
        c = np.asarray(tr[s]["reward_mean"], np.float64)
        conv[s] = convergence_step(tr[s]["env_steps"], c)
        b = convergence_steps(tr[s]["env_steps"], r.apply(s, c))
        boot[s] = np.where(np.isnan(b), np.inf, b)  # never settled: later than any step
    values = [
        _value(s, np.inf if np.isnan(conv[s]) else conv[s], interval(boot[s]), ".3g")
        | {"never_share": float(np.isinf(boot[s]).mean())}
        for s in (CONT, HYB, OPT)
    ]
    for v in values:
        v["text"] += f" steps (not settled in {v['never_share']:.0%} of resamples)"
    parts = []
    for s in (CONT, HYB):
        margin = CONVERGED_BY - boot[s]
        ci = interval(margin)
        m = CONVERGED_BY - (np.inf if np.isnan(conv[s]) else conv[s])
        parts.append(_part(f"{s} settles by {CONVERGED_BY:.0e}: margin", m, ci,
                           judge(ci, strict=False), "+.3g"))  # fmt: skip
    fast = np.maximum(boot[CONT], boot[HYB])
    later = np.where(np.isinf(fast), -np.inf, boot[OPT] - fast)
    later = np.where(np.isnan(later), np.inf, later)  # options never, the others settled
    ci = interval(later)
    c0 = {s: np.inf if np.isnan(conv[s]) else conv[s] for s in conv}
    f0 = max(c0[CONT], c0[HYB])
    m0 = -np.inf if np.isinf(f0) else c0[OPT] - f0
    parts.append(_part("options later than both: margin", m0, ci, judge(ci), "+.3g"))
    method = (
        f"{UNPAIRED.replace('over seeds', 'over the seeds of the evaluation curves')}; each "
        "resample's mean curve dated by the rule of the paper's procedure (never settled: "
        "later than any step)"
    )
    n_seeds = {s: len(tr[s]["reward_mean"]) for s in (CONT, HYB, OPT)}
    n_ep = data.get("sweep", {}).get("train", {}).get("eval_episodes")
    return combine(p["verdict"] for p in parts), _uncertainty(method, n_seeds, n_ep, values, parts)


def u_beats_idm(data, seeds, row):
    setups = [s for s in data["training"]]
    why = _setups(data, seeds, setups)
    if why or not setups:
        return _not_measured(why or "no learned policy")
    r = Resampler()
    dens = seeds[setups[0]]["densities"]
    parts, n_seeds = [], {}
    for s in setups:
        vs = _per_seed(seeds, s, lambda x: x["density"]["reward_vs_idm"])  # (S, D)
        n_seeds[s] = len(vs)
        boot = r.apply(s, vs)
        for i, d in enumerate(dens):
            ci = interval(boot[:, i])
            parts.append(_part(f"{s} at {d:g}", float(vs[:, i].mean()), ci, judge(ci)))
    verdicts = [p["verdict"] for p in parts]
    count = {v: verdicts.count(v) for v in (HOLDS, FAILS, INCONCLUSIVE)}
    worst = sorted(parts, key=lambda p: p["mean"])[:LOSSES_SHOWN]
    text = (
        f"policy - IDM/MOBIL per (policy, density), mean over seeds [95 %]: {count[HOLDS]} of "
        f"{len(parts)} pairs hold, {count[FAILS]} do not, {count[INCONCLUSIVE]} inconclusive; "
        "the smallest: " + "; ".join(p["text"] for p in worst)
    )
    n_ep = _episodes(seeds, setups[0])
    return combine(verdicts), _uncertainty(PAIRED, n_seeds, n_ep, parts=parts, text=text)


def _compare(r, per, pairs, fmt="+.3f", what="") -> list:
    """Parts 'a - b > 0' for each (a, b) of per-seed values per[setup]."""
    out = []
    for a, b in pairs:
        m, ci = bootstrap_diff(per[a], per[b], (a, b), r)
        out.append(_part(f"{a} - {b}{what}", m, ci, judge(ci), fmt))
    return out


def _above_range(data, seeds, need, metric):
    """(per-seed means over the test densities above the training range {setup: (S,)},
    those densities) or (None, why)."""
    why = _setups(data, seeds, need)
    if why:
        return None, why
    _, top, src = training_range(data)
    if top is None:
        return None, f"the training range's upper end is unknown ({src})"
    dens = np.asarray(seeds[need[0]]["densities"], np.float64)
    sel = dens > top
    if not sel.any():
        return None, "no test density above the training range"
    per = {
        s: _per_seed(seeds, s, lambda x: np.nanmean(np.asarray(x["density"][metric])[sel]))
        for s in need
    }
    return per, dens[sel].tolist()


def _above_range_comparison(data, seeds, metric: str, what: str, higher_first: bool):
    """Continuous and hybrid against options and combined on the per-seed mean of
    `metric` over the test densities above the training range: each of the four pairs
    (a, b) asks a > b, with continuous and hybrid first (higher_first) or second."""
    need = [CONT, HYB, OPT, COMB]
    per, dens = _above_range(data, seeds, need, metric)
    if per is None:
        return _not_measured(dens)
    r = Resampler()
    values = [_value(s, *bootstrap_mean(per[s], s, r)) for s in need]
    pairs = [(a, b) if higher_first else (b, a) for a in (CONT, HYB) for b in (OPT, COMB)]
    parts = _compare(r, per, pairs)
    method = f"{UNPAIRED}; per seed its mean {what} over the test densities {dens}"
    n_ep = _episodes(seeds, CONT) * len(dens)
    n_seeds = {s: len(per[s]) for s in need}
    return combine(p["verdict"] for p in parts), _uncertainty(method, n_seeds, n_ep, values, parts)


def u_high_density_best(data, seeds, row):
    return _above_range_comparison(data, seeds, "reward_mean", "reward", higher_first=True)


def _lane_stats(r, seeds, s):
    """(pooled mean, pooled std, largest overshoot, count) over every seed's lane changes
    of `s` and bootstrap samples (mean, std) resampling the seeds with their changes."""
    st = _per_seed(seeds, s, lambda x: [x["lane_changes"][k] for k in ("count", "sum", "sumsq")])
    shoot = _per_seed(seeds, s, lambda x: x["lane_changes"]["overshoot_max"])

    def pooled(z):
        n = z[..., 0]
        with np.errstate(invalid="ignore", divide="ignore"):
            mean = z[..., 1] / n
            std = np.sqrt(np.maximum(z[..., 2] / n - mean**2, 0.0))
        return mean, std

    m, sd = pooled(st.sum(axis=0))
    bm, bsd = pooled(r.apply(s, st, np.sum))
    big = float(np.nanmax(shoot)) if np.isfinite(shoot).any() else float("nan")
    return float(m), float(sd), big, int(st[:, 0].sum()), bm, bsd


def u_lane_changes(data, seeds, row):
    setups = [s for s in (*OPTION_SETUPS, CONT) if s in data["training"]]
    why = _setups(data, seeds, setups)
    if why or CONT not in setups or len(setups) < 2:
        return _not_measured(why or "needs the continuous setup and an option setup")
    r = Resampler()
    st = {s: _lane_stats(r, seeds, s) for s in setups}
    empty = [s for s in setups if st[s][3] == 0]
    if empty:
        return _not_measured(f"no lane changes in any seed: {', '.join(empty)}")
    values, parts = [], []
    for s in setups:
        m, sd, big, n, bm, bsd = st[s]
        values.append(_value(f"{s} mean time (s, {n} changes)", m, interval(bm), ".2f"))
        values.append(_value(f"{s} std (s)", sd, interval(bsd), ".2f"))
    for s in setups:
        if s == CONT:
            continue
        m, sd, big, _, bm, bsd = st[s]
        ci = interval(bm)
        parts.append(_part(f"{s} mean in [4, 6] s", m, ci, judge_band(ci, (4.0, 6.0)), ".2f"))
        ci = interval(0.5 - bsd)
        parts.append(_part(f"{s} 0.5 s - std", 0.5 - sd, ci, judge(ci, strict=False), "+.2f"))
        v = HOLDS if big <= 0.1 else FAILS
        parts.append(_part(f"{s} largest overshoot <= 0.1 m (over every seed)", big, None, v,
                           ".2f"))  # fmt: skip
        ci = interval(st[CONT][5] - bsd)
        parts.append(_part(f"continuous - {s} std", st[CONT][1] - sd, ci, judge(ci), "+.2f"))
    method = (
        "cluster bootstrap over seeds: each resample pools the lane changes (test densities "
        f"and overtaking benchmark) of its resampled seeds ({RESAMPLES:,} resamples, RNG "
        f"seed {BOOTSTRAP_SEED}, each setup on its own); the largest overshoot is read over "
        "every seed's changes, without an interval (a resample's maximum never exceeds the "
        "sample's)"
    )
    n_seeds = {s: seeds[s]["n_seeds"] for s in setups}
    n_ep = _episodes(seeds, CONT) * (len(seeds[CONT]["densities"]) + 1)
    return combine(p["verdict"] for p in parts), _uncertainty(method, n_seeds, n_ep, values, parts)


def u_combined_speed_change(data, seeds, row):
    why = _setups(data, seeds, [COMB])
    if why:
        return _not_measured(why)
    x = _per_seed(seeds, COMB, lambda s: np.nan if s["speed_change_share"] is None else
                  s["speed_change_share"])  # fmt: skip
    x = x[np.isfinite(x)]
    if x.size == 0:
        return _not_measured("no seed of the combined policy changed lanes")
    m, ci = bootstrap_mean(x, COMB)
    v = judge_band(ci, SPEED_CHANGE_BAND)
    lo, hi = SPEED_CHANGE_BAND
    parts = [_part(f"combined share in [{lo:.1%}, {hi:.1%}]", m, ci, v, ".3f")]
    method = (
        f"percentile bootstrap over seeds ({RESAMPLES:,} resamples, RNG seed "
        f"{BOOTSTRAP_SEED}) of each seed's share, its lane-change-option steps over every "
        "test density; seeds without a lane change left out"
    )
    n_ep = _episodes(seeds, COMB) * len(seeds[COMB]["densities"])
    return v, _uncertainty(method, {COMB: int(x.size)}, n_ep, [_value(COMB, m, ci)], parts)


def u_wall_clock(data, seeds, row):
    why = (
        "no interval: one training wall-clock per seed group (its seeds train vmapped in "
        "one program, so there is no time per seed), and two groups per setup are too few "
        "to resample; the verdict is the paper's procedure's"
    )
    n = {s: len(t.get("final_scores", [])) for s, t in data["training"].items()}
    return row["verdict"], {"method": "none", "why": why, "n_seeds": n, "text": why}


def u_option_setups_centred(data, seeds, row):
    setups = [s for s in OPTION_SETUPS if s in data["training"]]
    why = _setups(data, seeds, [CONT, *setups])
    if why or not setups:
        return _not_measured(why or "needs the continuous setup and an option setup")
    r = Resampler()
    per = {
        s: _per_seed(seeds, s, lambda x: np.nanmean(np.asarray(x["density"]["centre_offset"])))
        for s in (CONT, *setups)
    }
    values = [_value(f"{s} (m)", *bootstrap_mean(per[s], s, r)) for s in (CONT, *setups)]
    parts = []
    for s in setups:
        ci = interval(CENTRED_M - r.apply(s, per[s]))
        m = CENTRED_M - float(per[s].mean())
        parts.append(_part(f"{CENTRED_M} m - {s}", m, ci, judge(ci, strict=False)))
    parts += _compare(r, per, [(CONT, s) for s in setups])
    method = f"{UNPAIRED}; per seed its mean lane-centre offset over the test densities"
    n_ep = _episodes(seeds, CONT) * len(seeds[CONT]["densities"])
    n_seeds = {s: len(per[s]) for s in per}
    return combine(p["verdict"] for p in parts), _uncertainty(method, n_seeds, n_ep, values, parts)


def u_right_lane_less(data, seeds, row):
    return _above_range_comparison(
        data, seeds, "right_lane_share", "right-lane share", higher_first=False
    )


def u_velocity_profiles(data, seeds, row):
    setups = list(data["training"])
    if not {HYB, OPT, COMB} <= set(setups):
        return _not_measured("needs the hybrid, options and combined setups")
    why = _setups(data, seeds, setups)
    if why:
        return _not_measured(why)
    r = Resampler()
    rms = {s: _per_seed(seeds, s, lambda x: x["overtaking"]["rms_jerk"]) for s in setups}
    jumps = {s: _per_seed(seeds, s, lambda x: x["overtaking"]["jumps"]) for s in setups}
    values = [_value(f"{s} RMS jerk (m/s^3)", *bootstrap_mean(rms[s], s, r), ".2f") for s in setups]
    parts = _compare(r, rms, [(s, HYB) for s in setups if s != HYB], "+.2f", " RMS jerk")
    for s in (OPT, COMB):
        m, ci = bootstrap_mean(jumps[s], s, r)
        parts.append(_part(f"{s} jumps per seed", m, ci, judge(ci), ".1f"))
    method = (
        f"{UNPAIRED}; per seed the first overtaking episode's speed trace (the one the "
        "paper's procedure reads)"
    )
    n_seeds = {s: len(rms[s]) for s in setups}
    return combine(p["verdict"] for p in parts), _uncertainty(method, n_seeds, 1, values, parts)


UNCERTAINTY = {
    "no_crashes": u_no_crashes,
    "hybrid_best": u_hybrid_best,
    "convergence": u_convergence,
    "beats_idm": u_beats_idm,
    "high_density_best": u_high_density_best,
    "lane_changes": u_lane_changes,
    "combined_speed_change": u_combined_speed_change,
    "wall_clock": u_wall_clock,
    "option_setups_centred": u_option_setups_centred,
    "right_lane_less": u_right_lane_less,
    "velocity_profiles": u_velocity_profiles,
}
"""Per check: (data, seeds, its row) -> (the verdict over all seeds, its uncertainty)."""


def claims(data: dict) -> list[dict]:
    """One row per claim of the paper, in the order of the issue (none left out), each
    with the paper's sentence it reads. With every seed's tests in data["seeds"]
    (`optdrive test-seeds`, `experiments.seeds.summarise`) each row also carries its
    uncertainty and the verdict over all seeds (module docstring)."""
    seeds = data.get("seeds") or {}
    out = []
    for check in CHECKS:
        row = check(data)
        row = {"claim": row["claim"], "paper": PAPER[check.__name__]} | row
        if seeds:
            verdict, unc = UNCERTAINTY[check.__name__](data, seeds, row)
            row |= {"verdict": verdict, "verdict_paper": row["verdict"], "uncertainty": unc}
        out.append(row)
    return out
