"""The one metrics set: what evaluation, the tests across densities, the report, the CLI,
rendering and the benchmarks say about a `Trajectory`.

Per episode (counted steps only, `alive`), `episode_metrics` (jnp: inside jit or on NumPy
traces), each (...,):
  steps, return, reward_mean (per step), collisions (ego, 0 / 1 per episode),
  speed_mean (m/s), distance (m), following_distance (mean bumper gap to the leader over
  the steps that have one within d_max, m; NaN if none), right_lane_share (share of steps
  in lane 0), centre_offset (mean |d - lane centre|, m), lane_changes (completed),
  bound_violations, other_collisions.

Lane changes, one definition everywhere (`lane_change_steps`): a lane change starts when
the ego leaves the band |d - c| < BAND around the centre c of its lane and completes when
it is centred (|d - c'| < CENTRED, the options' tolerance eps_d) in another lane; coming
back centred to the same lane abandons it. Its time runs from the last step the ego was
centred in the old lane, or held still inside its band (moving less than REST per step),
to the first step it is centred in the new one, however long it stalls on the way. Its
overshoot is how far the ego goes past the new centre from the start until
OVERSHOOT_WINDOW after the arrival, the start of the next change, the start of a next
lane-change option (option setups: the master chose another change once this one's option
ended), or the ego having stayed centred for SETTLED, whichever comes first.

Jerk (`jerk_rms`): the RMS jerk of the speed (m/s^3) per episode, the second difference
of v over three consecutive counted steps of one episode divided by dt^2: the paper's
smoothness measure (the definition of experiments.claims.overtaking_jerk, per episode).

Reward costs (`reward_costs`): the mean reward per step split by term, recomputed from the
traces, so that two drivers' scores can be compared term by term.

Option activity (NumPy): the share of counted steps each option is active (in either
slot); the speed-change share: among steps with a lane-change option active, those with a
velocity-change option active too (the combined setup's concurrent manoeuvres).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from optdrive.options.core import LL, LR, OPTION_NAMES, REASON_NAMES, VD, VI
from optdrive.sim.reward import PENALTIES, penalties, penalty_weights

UNSAFE = REASON_NAMES.index("unsafe")
BAND = 0.25
"""Leaving this distance (m) from the lane centre starts a lane change."""
CENTRED = 0.05
"""Within this distance (m) of a lane centre the ego is centred (start and end times)."""
REST = 1e-4
"""Moving less than this (m) in a step, inside the band, the ego is not changing lanes
(the options' lane change moves 3e-4 m in its first step, then more)."""
OVERSHOOT_WINDOW = 3.0
"""Seconds after a lane change's arrival in which its overshoot is measured."""
SETTLED = 1.0
"""Centred this long (s) after its arrival, a lane change is over: a later excursion is a
manoeuvre of its own (say a next lane change begun and given up), not its overshoot."""

EPISODE_METRICS = (
    "steps",
    "return",
    "reward_mean",
    "collisions",
    "speed_mean",
    "distance",
    "following_distance",
    "right_lane_share",
    "centre_offset",
    "lane_changes",
    "bound_violations",
    "other_collisions",
)


def _shift(x, fill):
    """x (..., T) moved one step later along the last axis: out[t] = x[t - 1], fill at 0."""
    pad = jnp.full(x.shape[:-1] + (1,), fill, x.dtype)
    return jnp.concatenate([pad, x[..., :-1]], axis=-1)


def lane_change_steps(d, alive, first, road, dt: float) -> dict:
    """Lane changes step by step (see the module docstring), each (..., T):
    started, completed (bool), time (s at the completing step, else 0), origin (the lane
    index left, at the completing step), centred (bool: within CENTRED of a lane centre).

    d (..., T) ego lateral offset (m); alive, first (..., T) bool (Trajectory fields): the
    tracking restarts where an episode begins."""
    d = jnp.asarray(d)
    alive, first = jnp.asarray(alive, bool), jnp.asarray(first, bool)
    t = jnp.arange(d.shape[-1], dtype=jnp.int32)
    lane = road.lane_of(d)
    off = jnp.abs(d - road.lane_center(lane))
    centred = alive & (off < CENTRED)
    out = alive & (off >= BAND)
    # held still inside the band it has not left since it was last centred: not changing
    # lanes yet (an ego waiting a few cm off its centre does not count the wait as part of
    # the change; a change that stalls near its new centre still counts to the end)
    last_centred = jax.lax.cummax(jnp.where(centred | first, t, -1), axis=d.ndim - 1)
    last_out = jax.lax.cummax(jnp.where(out, t, -1), axis=d.ndim - 1)
    still = ~out & (last_out < last_centred) & (jnp.abs(d - _shift(d, jnp.nan)) < REST)
    anchor = centred | first | (alive & still)  # where the tracker knows the ego's lane
    last_anchor = jax.lax.cummax(jnp.where(anchor, t, -1), axis=d.ndim - 1)
    prev_anchor = _shift(last_anchor, -1)
    origin = jnp.take_along_axis(lane, jnp.maximum(prev_anchor, 0), axis=-1)
    completed = centred & ~first & (prev_anchor >= 0) & (lane != origin)
    prev_out = _shift(last_out, -1)
    return {
        "started": out & (prev_out < last_anchor),
        "completed": completed,
        "time": jnp.where(completed, (t - prev_anchor) * dt, 0.0),
        "origin": origin,
        "centred": centred,
    }


def episode_metrics(tr, road, dt: float, d_max: float) -> dict:
    """Metrics (...,) of a Trajectory with leaves (..., T): one value per episode."""
    w = jnp.asarray(tr.alive, bool)
    wf = w.astype(jnp.float32)
    n = jnp.maximum(jnp.sum(wf, -1), 1.0)

    def mean(x):
        return jnp.sum(wf * x, -1) / n

    d = jnp.asarray(tr.d)
    lane = road.lane_of(d)
    ret = jnp.sum(wf * tr.reward, -1)
    lead = w & (jnp.asarray(tr.gap) < d_max - 1e-3)
    n_lead = jnp.sum(lead, -1)
    follow = jnp.sum(jnp.where(lead, tr.gap, 0.0), -1) / jnp.maximum(n_lead, 1)
    lc = lane_change_steps(d, w, tr.first, road, dt)
    return {
        "steps": jnp.sum(w, -1, dtype=jnp.int32),
        "return": ret,
        "reward_mean": ret / n,
        "collisions": jnp.sum(tr.collision & w, -1, dtype=jnp.int32),
        "speed_mean": mean(tr.v),
        "distance": jnp.sum(wf * tr.v, -1) * dt,
        "following_distance": jnp.where(n_lead > 0, follow, jnp.nan),
        "right_lane_share": mean(lane == 0),
        "centre_offset": mean(jnp.abs(d - road.lane_center(lane))),
        "lane_changes": jnp.sum(lc["completed"], -1, dtype=jnp.int32),
        "bound_violations": jnp.sum(tr.violation & w, -1, dtype=jnp.int32),
        "other_collisions": jnp.sum(jnp.where(w, tr.other_collisions, 0), -1, dtype=jnp.int32),
    }


def jerk_rms(tr, dt: float):
    """RMS jerk of the speed (m/s^3) of each episode (...,) of a Trajectory (..., T): the
    second difference v[t] - 2 v[t-1] + v[t-2] over three consecutive counted steps of one
    episode (none of t-1, t begins an episode), / dt^2; NaN for an episode of fewer than
    three counted steps. jnp: inside jit or on NumPy traces."""
    v = jnp.asarray(tr.v, jnp.float32)
    w = jnp.asarray(tr.alive, bool)
    first = jnp.asarray(tr.first, bool)
    ok = w[..., 2:] & w[..., 1:-1] & w[..., :-2] & ~first[..., 1:-1] & ~first[..., 2:]
    j = (v[..., 2:] - 2.0 * v[..., 1:-1] + v[..., :-2]) / dt**2
    n = jnp.sum(ok, -1)
    rms = jnp.sqrt(jnp.sum(jnp.where(ok, j * j, 0.0), -1) / jnp.maximum(n, 1))
    return jnp.where(n > 0, rms, jnp.nan)


COSTS = ("cost_following", "cost_speed", "cost_centre", "cost_right", "cost_collision")
"""What each term takes from the reward per step (`reward_costs`), in the order of
sim.reward.PENALTIES, then collisions."""


def trace_penalties(tr, road, params) -> dict:
    """The reward's penalties p_f, p_v, p_c, p_r (each (..., T)) of a Trajectory's steps,
    recomputed from its traces by sim.reward.penalties; params: the EnvParams to score
    them under (a rollout's own, or another reward shape of the same traffic)."""
    return penalties(
        road,
        params,
        jnp.asarray(tr.v),
        jnp.asarray(tr.d),
        jnp.asarray(tr.gap),
        jnp.asarray(tr.right_open),
    )


def reward_costs(tr, road, params) -> dict:
    """The mean reward per step of each episode split by what lowers it, each (...,):
    cost_following, cost_speed, cost_centre, cost_right (the mean of w_i p_i / sum(w) over
    the counted steps without a collision) and cost_collision (2 per colliding step: its
    reward is -1), so that reward_mean = 1 - the sum of the costs. The penalties are
    recomputed from the traces (v, d, gap, right_open) by the reward's own function; params: the
    EnvParams of the rollout (weights, speed limit, headway target)."""
    w = jnp.asarray(tr.alive, bool)
    n = jnp.maximum(jnp.sum(w, -1), 1).astype(jnp.float32)
    hit = w & jnp.asarray(tr.collision, bool)
    ok = (w & ~hit).astype(jnp.float32)
    p = trace_penalties(tr, road, params)
    share = penalty_weights(params)
    terms = zip(COSTS[:4], PENALTIES, strict=True)
    out = {c: jnp.sum(ok * share[k] * p[k], -1) / n for c, k in terms}
    out["cost_collision"] = 2.0 * jnp.sum(hit, -1) / n
    return out


def lane_change_events(tr, road, dt: float) -> list[dict]:
    """Every completed lane change of a Trajectory (leaves (..., T)), in NumPy: dicts of
    time (s), overshoot (m), direction (+1 left, -1 right) and cut (a lateral option
    terminated as unsafe on the way: the safety layer broke the change off, and the ego
    held its offset until a change could go on)."""
    d = np.asarray(tr.d, np.float64)
    d = d.reshape(-1, d.shape[-1])
    alive = np.reshape(np.asarray(tr.alive, bool), d.shape)
    first = np.reshape(tr.first, d.shape)
    reasons = np.asarray(tr.reasons)[..., 1]  # the lateral option's (the second slot)
    unsafe = np.reshape(reasons == UNSAFE, d.shape)
    # a lane-change option that begins at t: the lateral option before it ended at t - 1
    lat = np.reshape(np.asarray(tr.lat), d.shape)
    ended = np.reshape(reasons != REASON_NAMES.index("continues"), d.shape)
    new_change = np.zeros(d.shape, bool)
    new_change[:, 1:] = np.isin(lat[:, 1:], (LL, LR)) & ended[:, :-1]
    lc = jax.tree_util.tree_map(np.asarray, lane_change_steps(d, alive, first, road, dt))
    window = int(round(OVERSHOOT_WINDOW / dt))
    dwell = max(int(round(SETTLED / dt)), 1)
    centred = lc["centred"]
    # settled[i, t]: steps t - dwell + 1 .. t all centred
    run = np.zeros(d.shape[1] + 1, int)
    events = []
    for i in range(d.shape[0]):
        run[1:] = np.cumsum(centred[i])
        settled = np.zeros(d.shape[1], bool)
        settled[dwell - 1 :] = (run[dwell:] - run[:-dwell]) == dwell
        ends = np.flatnonzero(lc["completed"][i])
        steps = np.rint(lc["time"][i, ends] / dt).astype(int)
        starts = ends - steps + 1  # the first step off the old lane's centre
        for j, k in enumerate(ends):
            target = int(road.lane_of(d[i, k]))
            direction = 1.0 if target > int(lc["origin"][i, k]) else -1.0
            # past the new centre until the window closes or the next change begins (an
            # excursion that comes back to the same centre is this change's overshoot,
            # unless a next lane-change option made it)
            end = min(k + 1 + window, int(starts[j + 1]) if j + 1 < len(ends) else d.shape[1])
            chosen = np.flatnonzero(new_change[i, k + 1 : end])
            end = k + 1 + int(chosen[0]) if chosen.size else end
            calm = np.flatnonzero(settled[k:end])
            end = k + int(calm[0]) + 1 if calm.size else end
            past = direction * (d[i, starts[j] : end] - float(road.lane_center(target)))
            events.append(
                {
                    "time": float(lc["time"][i, k]),
                    "overshoot": float(max(past.max(), 0.0)),
                    "direction": direction,
                    "cut": bool(unsafe[i, starts[j] : k + 1].any()),
                }
            )
    return events


def lane_change_stats(tr, road, dt: float) -> dict:
    """Completed lane changes of a Trajectory: count and lists of times, overshoots and
    whether each was cut by an unsafe termination."""
    events = lane_change_events(tr, road, dt)
    return {
        "count": len(events),
        "times": [e["time"] for e in events],
        "overshoots": [e["overshoot"] for e in events],
        "cut": [e["cut"] for e in events],
    }


def option_activity(tr) -> dict:
    """Share of counted steps each option is active (in either slot); {} without options."""
    w = np.asarray(tr.alive, bool)
    lon, lat = np.asarray(tr.lon), np.asarray(tr.lat)
    if not ((lon >= 0) | (lat >= 0))[w].any():
        return {}
    n = max(int(w.sum()), 1)
    return {
        name: float((((lon == o) | (lat == o)) & w).sum() / n)
        for o, name in enumerate(OPTION_NAMES)
    }


def speed_change_during_lane_change(tr) -> float:
    """Share of lane-change-option steps with a velocity-change option active too (NaN: none)."""
    w = np.asarray(tr.alive, bool)
    lon, lat = np.asarray(tr.lon), np.asarray(tr.lat)
    changing = w & ((lat == LL) | (lat == LR))
    if not changing.any():
        return float("nan")
    return float((changing & ((lon == VD) | (lon == VI))).sum() / changing.sum())


def summary(values) -> dict:
    """mean / min / max / std / n of a list or array, ignoring NaN; NaNs if empty."""
    x = np.asarray(values, np.float64).ravel()
    x = x[np.isfinite(x)]
    if x.size == 0:
        nan = float("nan")
        return {"mean": nan, "min": nan, "max": nan, "std": nan, "n": 0}
    return {
        "mean": float(x.mean()),
        "min": float(x.min()),
        "max": float(x.max()),
        "std": float(x.std()),
        "n": int(x.size),
    }


def ema(x, alpha: float = 0.1) -> np.ndarray:
    """Exponential moving average along the last axis: y_t = alpha x_t + (1 - alpha) y_{t-1}."""
    x = np.asarray(x, np.float64)
    y = np.empty_like(x)
    if x.shape[-1] == 0:
        return y
    y[..., 0] = x[..., 0]
    for t in range(1, x.shape[-1]):
        y[..., t] = alpha * x[..., t] + (1 - alpha) * y[..., t - 1]
    return y
