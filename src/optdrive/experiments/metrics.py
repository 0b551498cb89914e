"""The report's numbers from a driver's traces (`drive.py`), in NumPy.

Per episode (only the steps that count, `alive`):
  reward_mean, return, speed_mean (m/s), following_distance (mean bumper gap to the
  leader in the ego's lane over the steps that have one within d_max, m; NaN if none),
  right_lane_share, centre_offset (mean |d - lane centre|, m), collisions (0 / 1).
Lane changes (every change of the ego's lane index): the manoeuvre is the run of steps
around the crossing in which the ego moves towards the new lane faster than
LC_SPEED; its time is that run's length (s); its overshoot is how far the ego goes past the
new lane's centre (m) during the run and the OVERSHOOT_WINDOW after it.
Option activity: the share of counted steps each option is active (in either slot); the
speed-change share: among steps with a lane-change option active, those with a velocity
change option active too (the combined setup's concurrent manoeuvres).
"""

from __future__ import annotations

import numpy as np

from optdrive.options.core import LL, LR, OPTION_NAMES, VD, VI

LC_SPEED = 0.1  # m/s: lateral speed above which the ego is changing lanes
OVERSHOOT_WINDOW = 3.0  # s

EPISODE_METRICS = (
    "reward_mean",
    "return",
    "speed_mean",
    "following_distance",
    "right_lane_share",
    "centre_offset",
    "collisions",
)


def _lane(d, lane_width, n_lanes):
    return np.clip(np.floor(d / lane_width), 0, n_lanes - 1).astype(int)


def episode_metrics(tr: dict, lane_width: float, n_lanes: int, d_max: float) -> dict:
    """Metrics (...,) of traces (..., T): one value per episode (see the module docstring)."""
    w = np.asarray(tr["alive"], bool)
    n = np.maximum(w.sum(-1), 1)
    d = np.asarray(tr["d"], np.float64)
    lane = _lane(d, lane_width, n_lanes)
    offset = np.abs(d - (lane + 0.5) * lane_width)
    lead = w & (np.asarray(tr["gap"]) < d_max - 1e-3)
    n_lead = lead.sum(-1)
    with np.errstate(invalid="ignore", divide="ignore"):
        follow = np.where(n_lead > 0, (tr["gap"] * lead).sum(-1) / n_lead, np.nan)
    ret = (np.asarray(tr["reward"], np.float64) * w).sum(-1)
    return {
        "reward_mean": ret / n,
        "return": ret,
        "speed_mean": (tr["v"] * w).sum(-1) / n,
        "following_distance": follow,
        "right_lane_share": ((lane == 0) & w).sum(-1) / n,
        "centre_offset": (offset * w).sum(-1) / n,
        "collisions": np.asarray(tr["collision"], bool).sum(-1),
    }


def lane_changes(d, alive, dt: float, lane_width: float, n_lanes: int) -> list[dict]:
    """Lane changes of one episode (d, alive: (T,)): time (s), overshoot (m), direction.

    Crossings inside one uninterrupted lateral move (0 -> 2 in one go) are one manoeuvre to
    the last lane; the overshoot window ends where the next manoeuvre begins."""
    d = np.asarray(d, np.float64)[np.asarray(alive, bool)]
    if d.size < 2:
        return []
    lane = _lane(d, lane_width, n_lanes)
    vel = np.diff(d, prepend=d[0]) / dt  # lateral speed into each step
    moves = []  # [start, end, direction, target lane]
    for k in np.flatnonzero(np.diff(lane) != 0) + 1:
        direction = float(np.sign(lane[k] - lane[k - 1]))
        moving = direction * vel > LC_SPEED
        a = k
        while a - 1 >= 0 and moving[a - 1]:
            a -= 1
        b = k
        while b + 1 < d.size and moving[b + 1]:
            b += 1
        if moves and moves[-1][0] == a and moves[-1][2] == direction:
            moves[-1][1], moves[-1][3] = b, lane[k]
        else:
            moves.append([a, b, direction, lane[k]])
    window = int(round(OVERSHOOT_WINDOW / dt))
    out = []
    for i, (a, b, direction, target_lane) in enumerate(moves):
        end = min(b + 1 + window, moves[i + 1][0] if i + 1 < len(moves) else d.size)
        past = direction * (d[a:end] - (target_lane + 0.5) * lane_width)
        out.append(
            {
                "time": (b - a + 1) * dt,
                "overshoot": float(max(past.max(), 0.0)),
                "direction": direction,
            }
        )
    return out


def lane_change_stats(tr: dict, dt: float, lane_width: float, n_lanes: int) -> dict:
    """Lane changes of all episodes of traces (..., T): lists of times and overshoots."""
    d = np.asarray(tr["d"]).reshape(-1, np.shape(tr["d"])[-1])
    alive = np.asarray(tr["alive"]).reshape(d.shape)
    events = [
        e for i in range(d.shape[0]) for e in lane_changes(d[i], alive[i], dt, lane_width, n_lanes)
    ]
    return {
        "count": len(events),
        "times": [e["time"] for e in events],
        "overshoots": [e["overshoot"] for e in events],
    }


def option_activity(tr: dict) -> dict:
    """Share of counted steps each option is active (in either slot); {} without options."""
    w = np.asarray(tr["alive"], bool)
    lon, lat = np.asarray(tr["lon"]), np.asarray(tr["lat"])
    if not ((lon >= 0) | (lat >= 0))[w].any():
        return {}
    n = max(int(w.sum()), 1)
    return {
        name: float((((lon == o) | (lat == o)) & w).sum() / n)
        for o, name in enumerate(OPTION_NAMES)
    }


def speed_change_during_lane_change(tr: dict) -> float:
    """Share of lane-change-option steps with a velocity-change option active too (NaN: none)."""
    w = np.asarray(tr["alive"], bool)
    lon, lat = np.asarray(tr["lon"]), np.asarray(tr["lat"])
    changing = w & ((lat == LL) | (lat == LR))
    if not changing.any():
        return float("nan")
    return float((changing & ((lon == VD) | (lon == VI))).sum() / changing.sum())


def summary(values) -> dict:
    """mean / min / max / std of a list or array, ignoring NaN; NaNs if empty."""
    x = np.asarray(values, np.float64).ravel()
    x = x[np.isfinite(x)]
    if x.size == 0:
        return {
            "mean": float("nan"),
            "min": float("nan"),
            "max": float("nan"),
            "std": float("nan"),
            "n": 0,
        }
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
