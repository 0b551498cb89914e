"""`score`: drive an agent on a suite's tasks and measure it with the one metrics set
(rollout.metrics), beside the reference drivers' scorecards.

Per task (E episodes; "counted" steps are those before the episode ended):
  reward_mean, reward_ci   the mean over episodes of each episode's mean reward per step,
                           with a 95 % Student-t interval over the E episodes
                           (mean +- t(0.975, E - 1) s / sqrt(E))
  collisions               ego collisions (an episode ends at its first), and per 1000
                           counted steps (the raw collision rate, with --no-safety too)
  intervention_rate        share of counted steps on which the safety layer changed the
                           agent's action: its master choice was not open
                           (Trajectory.overridden: the options kept the active option or
                           took the emergency one), or a continuous part's reference
                           changed by more than CHANGE_TOL (below). None without the
                           safety layer (--no-safety). Apart: override_rate (the
                           choices) and change_rate (the continuous parts). Through
                           sigma_pwl any x != 0 asks for a share of the bounds' span, so
                           the continuous parts change on most steps where the safe bounds
                           are narrower than the physical ones: |change| says by how much
  dv_change_mean,          the mean over counted steps of |change| (m/s, m) of the
  dd_change_mean           continuous parts, Delta-v and Delta-d in order (continuous: both;
                           hybrid: Delta-v; option modes: None): the reference
                           sigma_pwl(x; safe bounds) the agent's normalised action x gives
                           under the bounds the step applied, minus sigma_pwl(x; physical
                           bounds) it gives under the bounds of the same state with the
                           safety layer off (EnvParams.safety_layer = 0: physical limits,
                           road edges), `reference_change`
  lane_changes             completed lane changes (metrics.lane_change_steps), per km
                           driven, and their mean time (s; None without any)
  jerk_rms                 the mean over episodes of the RMS jerk of the speed (m/s^3,
                           metrics.jerk_rms)
  speed_mean, right_lane_share, centre_offset   means over episodes (metrics.episode_metrics)
  bound_violations         steps whose reference left the bounds (Trajectory.violation)
Overall: the tasks weigh equally in the means (reward, jerk, speed, right-lane share,
centre offset); the reward's interval combines the tasks' standard errors as independent
strata (s^2 = sum_k s_k^2 / E_k / K^2, Welch-Satterthwaite degrees of freedom); counts
are summed and rates pooled over all counted steps (collisions and interventions per
step, |change| per step, lane changes per km, their mean time per change).
"""

from __future__ import annotations

import math
import time

import jax.numpy as jnp
import numpy as np

from optdrive.benchmark import suite as suites
from optdrive.benchmark.agents import Agent, resolve
from optdrive.benchmark.drive import probed, trace_callable, trace_compiled
from optdrive.benchmark.suite import SUITE_VERSION, Task
from optdrive.rollout.metrics import episode_metrics, jerk_rms, lane_change_stats
from optdrive.sim.observation import obs_size
from optdrive.sim.road import make_road
from optdrive.sim.safety import sigma_pwl

LEVEL = 0.95
"""Level of the intervals."""
CHANGE_TOL = 1e-3
"""A continuous reference changed by more than this (m/s or m) is an intervention."""
PARTS = ("dv", "dd")
"""The low-level references the continuous parts of a master action set, in order."""


INTERVENTION_FIELDS = (
    "intervention_rate", "intervened_steps", "override_rate", "change_rate",
    "dv_change_mean", "dd_change_mean",
)  # fmt: skip
"""A score's figures of the safety layer's interventions (None until measured)."""


def t_quantile(df: float, level: float = LEVEL) -> float:
    """The two-sided Student-t quantile t((1 + level) / 2, df) (inf for df <= 0)."""
    if not df > 0:
        return math.inf
    from scipy.stats import t  # a dependency of JAX

    return float(t.ppf(0.5 + level / 2.0, df))


def mean_interval(x, level: float = LEVEL) -> tuple[float, float, float, float]:
    """(mean, lo, hi, sample standard deviation) of the values x (E,): the Student-t
    interval over them; NaN bounds for fewer than two values."""
    x = np.asarray(x, np.float64)
    m = float(x.mean())
    if x.size < 2:
        return m, math.nan, math.nan, math.nan
    s = float(x.std(ddof=1))
    h = t_quantile(x.size - 1, level) * s / math.sqrt(x.size)
    return m, m - h, m + h, s


def strata_interval(means, sds, ns, level: float = LEVEL) -> tuple[float, float, float]:
    """(mean, lo, hi) of the unweighted mean of K strata with means, sample standard
    deviations and sizes: se^2 = sum(s_k^2 / n_k) / K^2, Welch-Satterthwaite df."""
    means, sds, ns = (np.asarray(a, np.float64) for a in (means, sds, ns))
    k = means.size
    m = float(means.mean())
    a = sds**2 / ns / k**2
    if not np.all(np.isfinite(a)):
        return m, math.nan, math.nan
    var = float(a.sum())
    if var == 0.0:
        return m, m, m
    df = var**2 / float(np.sum(a**2 / np.maximum(ns - 1, 1)))
    h = t_quantile(df, level) * math.sqrt(var)
    return m, m - h, m + h


def reference_change(x, safe, phys, eps: float):
    """|sigma_pwl(x; safe bounds) - sigma_pwl(x; physical bounds)| (..., C) of each
    continuous part c < C of a normalised action x (..., C): part 0 through the Delta-v
    bounds (m/s), part 1 through the Delta-d bounds (m); safe, phys (..., 4) the bounds
    (dv_lo, dv_hi, dd_lo, dd_hi); eps: EnvParams.pwl_eps."""
    x, safe, phys = (jnp.asarray(a, jnp.float32) for a in (x, safe, phys))
    out = []
    for c in range(x.shape[-1]):
        lo, hi = 2 * c, 2 * c + 1
        a = sigma_pwl(x[..., c], safe[..., lo], safe[..., hi], eps)
        b = sigma_pwl(x[..., c], phys[..., lo], phys[..., hi], eps)
        out.append(jnp.abs(a - b))
    return np.asarray(jnp.stack(out, -1)) if out else np.zeros(x.shape, np.float32)


def _num(x):
    """A JSON-able float: None for NaN."""
    x = float(x)
    return None if math.isnan(x) else x


def jsonable(tree):
    """`tree` (dicts, lists, numbers) with NaN and infinite floats as None: strict JSON."""
    if isinstance(tree, dict):
        return {k: jsonable(v) for k, v in tree.items()}
    if isinstance(tree, list | tuple):
        return [jsonable(v) for v in tree]
    if isinstance(tree, float) and not math.isfinite(tree):
        return None
    return tree


def task_figures(task: Task, tr, probe, mode, safety: bool) -> dict:
    """The figures (module docstring) of one task's Trajectory (E, T) and probe."""
    road, dt, d_max = make_road(task.config), task.config.dt, task.config.d_max
    m = {k: np.asarray(v) for k, v in episode_metrics(tr, road, dt, d_max).items()}
    alive = np.asarray(tr.alive, bool)
    steps = int(alive.sum())
    mean, lo, hi, sd = mean_interval(m["reward_mean"])
    km = float(m["distance"].sum()) / 1000.0
    lc = lane_change_stats(tr, road, dt)
    collisions = int(m["collisions"].sum())
    out = {
        "episodes": int(alive.shape[0]),
        "steps": steps,
        "distance_km": km,
        "reward_mean": mean,
        "reward_ci": [_num(lo), _num(hi)],
        "reward_sd": _num(sd),
        "collisions": collisions,
        "collisions_per_1000_steps": 1000.0 * collisions / max(steps, 1),
        **dict.fromkeys(INTERVENTION_FIELDS),  # filled in where the safety layer was measured
        "lane_changes": int(lc["count"]),
        "lane_changes_per_km": lc["count"] / km if km > 0 else None,
        "lane_change_time_s": _num(np.mean(lc["times"])) if lc["times"] else None,
        "jerk_rms": _num(np.nanmean(np.asarray(jerk_rms(tr, dt)))),
        "speed_mean": float(m["speed_mean"].mean()),
        "right_lane_share": float(m["right_lane_share"].mean()),
        "centre_offset": float(m["centre_offset"].mean()),
        "bound_violations": int(m["bound_violations"].sum()),
    }
    if safety:
        n = max(steps, 1)
        over = alive & np.asarray(tr.overridden, bool)
        changed = np.zeros_like(over)
        if probe is not None:
            change = reference_change(probe["x"], probe["safe"], probe["phys"], _eps(task))
            changed = alive & (change > CHANGE_TOL).any(-1)
            for c in range(change.shape[-1]):
                total = float(np.where(alive, change[..., c], 0.0).sum())
                out[f"{PARTS[c]}_change_mean"] = total / n
        out["intervened_steps"] = int((over | changed).sum())
        out["intervention_rate"] = out["intervened_steps"] / n
        out["override_rate"] = int(over.sum()) / n
        out["change_rate"] = int(changed.sum()) / n if probe is not None else None
    return out


def _eps(task: Task) -> float:
    return float(task.params.pwl_eps)


def overall_figures(figs: list[dict]) -> dict:
    """The figures over tasks (module docstring) from their per-task figures."""

    def tot(k):
        return sum(f[k] for f in figs)

    def mean(k):
        vals = [f[k] for f in figs if f[k] is not None]
        return float(np.mean(vals)) if vals else None

    steps, km = tot("steps"), tot("distance_km")
    mean_r, lo, hi = strata_interval(
        [f["reward_mean"] for f in figs],
        [math.nan if f["reward_sd"] is None else f["reward_sd"] for f in figs],
        [f["episodes"] for f in figs],
    )
    n_lc = tot("lane_changes")
    lc_time = sum((f["lane_change_time_s"] or 0.0) * f["lane_changes"] for f in figs)
    out = {
        "tasks": len(figs),
        "episodes": tot("episodes"),
        "steps": steps,
        "distance_km": km,
        "reward_mean": mean_r,
        "reward_ci": [_num(lo), _num(hi)],
        "collisions": tot("collisions"),
        "collisions_per_1000_steps": 1000.0 * tot("collisions") / max(steps, 1),
        **dict.fromkeys(INTERVENTION_FIELDS),  # filled in where the safety layer was measured
        "lane_changes": n_lc,
        "lane_changes_per_km": n_lc / km if km > 0 else None,
        "lane_change_time_s": lc_time / n_lc if n_lc else None,
        "jerk_rms": mean("jerk_rms"),
        "speed_mean": mean("speed_mean"),
        "right_lane_share": mean("right_lane_share"),
        "centre_offset": mean("centre_offset"),
        "bound_violations": tot("bound_violations"),
    }
    if all(f["intervened_steps"] is not None for f in figs):
        out["intervened_steps"] = tot("intervened_steps")
        out["intervention_rate"] = out["intervened_steps"] / max(steps, 1)
    for k in ("override_rate", "change_rate", *(f"{p}_change_mean" for p in PARTS)):
        if all(f[k] is not None for f in figs):  # per step, pooled
            out[k] = sum(f[k] * f["steps"] for f in figs) / max(steps, 1)
    return out


def _check_agent(agent: Agent, tasks) -> None:
    if agent.obs_size is None:
        return
    for t in tasks:
        n = obs_size(t.config)
        if n != agent.obs_size:
            raise ValueError(
                f"agent {agent.name}: observes {agent.obs_size} values, task {t.name} gives "
                f"{n} (trained on another SimConfig: lanes, n_obs_vehicles)"
            )


def _tasks_of(suite) -> tuple[str, tuple[Task, ...]]:
    if isinstance(suite, str):
        return suite, suites.get_suite(suite)
    tasks = tuple(suite)
    if not tasks or not all(isinstance(t, Task) for t in tasks):
        raise ValueError("suite: a suite's name or a sequence of Tasks")
    return "custom", tasks


def score(
    agent,
    suite="full",
    *,
    mode=None,
    safety: bool = True,
    tasks=(),
    reference: bool = True,
    progress=None,
) -> dict:
    """Score `agent` on `suite` (a name of suite.SUITES, or a sequence of Tasks).

    agent: an agents.Agent, a fixed policy's name ('idm'), a shipped setup's name, a run
    directory, a TrainedRun, or a batched NumPy callable (then `mode` says which mode it
    drives; agents module docstring). mode: checked against the agent's otherwise.
    safety: False drives with EnvParams.safety_layer = 0 (no intervention figures; the
    collision rate is the raw one). tasks: names of a subset of the suite's tasks.
    reference: attach the shipped reference scorecard's rows (`reference.reference_rows`).
    progress: a print-like callable told of each task group as it starts.

    Returns {suite, suite_version, fingerprint, agent, safety_layer, tasks: {name:
    figures}, overall, commit, wall_s[, reference]} (figures: module docstring)."""
    from optdrive.benchmark.reference import reference_rows
    from optdrive.experiments.provenance import code_commit

    name, all_tasks = _tasks_of(suite)
    chosen = suites.select(all_tasks, tasks)
    a = resolve(agent, mode)
    _check_agent(a, chosen)
    t0 = time.perf_counter()
    figs: dict[str, dict] = {}
    for group in suites.groups(chosen):
        if progress is not None:
            names = ", ".join(t.name for t in group)
            how = "compiled" if a.compiled else "vector env"
            progress(f"driving {a.name} ({how}): {names}")
        if a.compiled:
            traces = trace_compiled(a, group, safety)
        else:
            traces = [trace_callable(a, t, safety) for t in group]
        for t, (tr, probe) in zip(group, traces, strict=True):
            figs[t.name] = task_figures(t, tr, probe if probed(a, safety) else None, a.mode, safety)
    out = {
        "suite": name,
        "suite_version": SUITE_VERSION,
        "fingerprint": suites.fingerprint(chosen),
        "agent": a.describe(),
        "safety_layer": bool(safety),
        "tasks": {t.name: figs[t.name] for t in chosen},
        "overall": overall_figures([figs[t.name] for t in chosen]),
        "commit": code_commit(),
        "wall_s": time.perf_counter() - t0,
    }
    if reference and name != "custom":
        out["reference"] = reference_rows(name, [t.name for t in chosen], safety)
    return jsonable(out)


__all__ = [
    "CHANGE_TOL",
    "LEVEL",
    "mean_interval",
    "overall_figures",
    "reference_change",
    "score",
    "strata_interval",
    "t_quantile",
    "task_figures",
]
