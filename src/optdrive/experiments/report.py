"""The reproduction's report: results.json (every number), PNG figures, report.md and
report.html (the same blocks), from the finished units of a sweep folder.
"""

from __future__ import annotations

import html
import json
import platform
from pathlib import Path
from types import SimpleNamespace

import numpy as np

from optdrive.experiments.choices import choices
from optdrive.experiments.claims import OPTION_SETUPS, claims, training_range
from optdrive.experiments.config import IDM, Sweep, Unit
from optdrive.experiments.units import load_traces, run_dir
from optdrive.options.core import LATERAL, LONGITUDINAL, OPTION_NAMES
from optdrive.rollout import metrics as M
from optdrive.runtime.files import read_json
from optdrive.train.logs import read_csv

DENSITY_METRICS = {
    "reward_mean": "reward per step",
    "speed_mean": "mean speed (m/s)",
    "following_distance": "following distance (m)",
    "right_lane_share": "right-lane share",
    "centre_offset": "lane-centre offset (m)",
    "lane_change_time": "lane-change time (s)",
    "collisions": "collisions per episode",
}
OPTION_LANE_CHANGES = "lane_change_time_options"
"""The density figures' extra panel: the option setups' lane-change times on a scale of
their own (the continuous policy's 0..368 s band flattens them in the shared panel)."""
EMA_ALPHA = 0.1
"""The paper's smoothing of its training figure (a second figure here; the main one is raw)."""


def _finite(x):
    """JSON-safe: NaN / inf become None."""
    if isinstance(x, dict):
        return {k: _finite(v) for k, v in x.items()}
    if isinstance(x, list | tuple):
        return [_finite(v) for v in x]
    if isinstance(x, float | np.floating):
        return float(x) if np.isfinite(x) else None
    if isinstance(x, np.integer):
        return int(x)
    return x


# -- training ------------------------------------------------------------------------------
def training_data(out: Path, sw: Sweep, setup: str, results: dict) -> dict:
    """Evaluation curves (R, K), collisions, per-seed final scores, wall-clock of a setup."""
    evals, episodes, walls = [], [], []
    for g in range(sw.seed_groups):
        d = run_dir(out, setup, g)
        evals.append(read_csv(d / "eval.csv"))
        episodes.append(read_csv(d / "episodes.csv"))
        walls.append(results[Unit("train", setup, g).name]["summary"]["train_wall_s"])
    eps = sorted({int(r["episode"]) for r in evals[0]})
    curve = []  # (R, K) reward_mean per global seed
    wall_at = np.zeros(len(eps))
    for g, rows in enumerate(evals):
        by = {(int(r["seed"]), int(r["episode"])): r for r in rows}
        for s in range(len(sw.group_seeds(g))):
            curve.append([by[(s, e)]["reward_mean"] for e in eps])
        wall_at += np.array([by[(0, e)]["train_wall_s"] for e in eps]) / sw.seed_groups
    curve = np.asarray(curve, np.float64)
    start = int(np.ceil(2 / 3 * sw.train.episodes - 1e-9))
    late = np.array([e >= start for e in eps])
    return {
        "episodes": eps,
        "env_steps": [e * sw.train.episode_steps for e in eps],
        "train_wall_s_at": wall_at.tolist(),
        "reward_mean": curve.tolist(),
        "final_scores": curve[:, late].mean(axis=1).tolist(),
        "train_collisions": int(sum(r["collisions"] for rows in episodes for r in rows)),
        "eval_collisions": int(sum(r["collisions"] for rows in evals for r in rows)),
        "train_wall_s": float(sum(walls)),
        "seed_steps": sw.train.seeds * sw.train.episodes * sw.train.episode_steps,
    }


def _curve_band(t: dict, x_key: str, alpha: float = 0.1) -> dict:
    """Mean and min-max band over seeds of the evaluation curves, EMA(alpha)-smoothed per
    seed (alpha = 1: the raw evaluation means)."""
    sm = M.ema(np.asarray(t["reward_mean"]), alpha)
    return {
        x_key: t[x_key],
        "mean": sm.mean(0).tolist(),
        "min": sm.min(0).tolist(),
        "max": sm.max(0).tolist(),
    }


# -- tests ---------------------------------------------------------------------------------
SLOTS = {"longitudinal": LONGITUDINAL, "lateral": LATERAL}
POOLED_SLOT = "either slot (not recorded by slot)"


def option_slots(lon, lat, alive) -> dict:
    """Share of counted steps each option holds the longitudinal and the lateral slot:
    {'longitudinal': {option: share}, 'lateral': {...}}; {} without options (like
    rollout.metrics.option_activity, which counts an option active in either slot)."""
    w = np.asarray(alive, bool)
    lon, lat = np.asarray(lon), np.asarray(lat)
    if not ((lon >= 0) | (lat >= 0))[w].any():
        return {}
    n = max(int(w.sum()), 1)
    ids = {"longitudinal": lon, "lateral": lat}
    return {
        slot: {OPTION_NAMES[o]: float(((ids[slot] == o) & w).sum() / n) for o in opts}
        for slot, opts in SLOTS.items()
    }


def slot_shares(test: dict) -> dict:
    """A policy's option activity by slot for the figure: the per-slot record where the
    test has one; from an older results.json's pooled shares (active in either slot) the
    options only one slot can hold go to that slot, and those both slots can hold
    (emergency, maintain) to a panel of their own, as recorded."""
    if test.get("option_activity_slots"):
        return test["option_activity_slots"]
    pooled = test.get("option_activity") or {}
    if not pooled:
        return {}
    both = set(LONGITUDINAL) & set(LATERAL)
    out = {
        slot: {OPTION_NAMES[o]: pooled[OPTION_NAMES[o]] for o in opts if o not in both}
        for slot, opts in SLOTS.items()
    }
    return out | {POOLED_SLOT: {OPTION_NAMES[o]: pooled[OPTION_NAMES[o]] for o in sorted(both)}}


BAND = ("q25", "q75")
"""The density figures' bands: the interquartile range of the test episodes at each density
(their lowest to highest spans 0 to 1 for a share where one episode keeps right and
another does not)."""


def quartiles(per_density) -> dict:
    """{'q25': [D], 'q75': [D]}: the quartiles of each density's values (NaN ignored)."""
    out = {q: [] for q in BAND}
    for values in per_density:
        x = np.asarray([np.nan if v is None else v for v in np.ravel(values)], np.float64)
        x = x[np.isfinite(x)]
        for q, pct in zip(BAND, (25, 75), strict=True):
            out[q].append(float(np.percentile(x, pct)) if x.size else float("nan"))
    return out


def test_data(out: Path, sw: Sweep, name: str, result: dict) -> dict:
    import jax

    from optdrive.sim.road import make_road

    sim = sw.train.sim
    road, dt, dmax = make_road(sim), sim.dt, sim.d_max
    tr = load_traces(out / result["traces"])
    dens, over = tr["density"], tr["overtaking"]
    per = {k: np.asarray(v) for k, v in M.episode_metrics(dens, road, dt, dmax).items()}  # (D, E)
    # the reward split by term: where one driver's score is lost against another's
    per |= {k: np.asarray(v) for k, v in M.reward_costs(dens, road, sw.train.env_params()).items()}
    n_dens = len(sw.test_densities)
    density = {"densities": list(sw.test_densities)}
    for k in (*M.EPISODE_METRICS, *M.COSTS):
        density[k] = {
            s: [M.summary(per[k][i])[s] for i in range(n_dens)] for s in ("mean", "min", "max")
        } | quartiles([per[k][i] for i in range(n_dens)])
    per_density = [
        M.lane_change_stats(jax.tree_util.tree_map(lambda x, i=i: x[i], dens), road, dt)
        for i in range(n_dens)
    ]
    lct = [M.summary(x["times"]) for x in per_density]
    density["lane_change_time"] = {s: [x[s] for x in lct] for s in ("mean", "min", "max")}
    density["lane_change_time"] |= quartiles([x["times"] for x in per_density])
    lc_o = M.lane_change_stats(over, road, dt)
    times = [t for x in (*per_density, lc_o) for t in x["times"]]
    shoots = [o for x in (*per_density, lc_o) for o in x["overshoots"]]
    cut = [c for x in (*per_density, lc_o) for c in x["cut"]]
    alive = over.alive[0].astype(bool)
    over_m = M.episode_metrics(over, road, dt, dmax)
    return {
        "density": density,
        "lane_changes": {
            "count": len(times),
            "time": M.summary(times),
            "overshoot": M.summary(shoots),
            "cut": int(sum(cut)),
            "time_uncut": M.summary([t for t, c in zip(times, cut, strict=True) if not c]),
        },
        "option_activity": M.option_activity(dens),
        "option_activity_slots": option_slots(dens.lon, dens.lat, dens.alive),
        "speed_change_share": M.speed_change_during_lane_change(dens),
        "test_collisions": int(np.asarray(dens.collision).sum() + np.asarray(over.collision).sum()),
        "overtaking": {
            "t": (np.flatnonzero(alive) * dt + dt).tolist(),
            "d": over.d[0][alive].tolist(),
            "v": over.v[0][alive].tolist(),
            "metrics": {k: M.summary(np.asarray(v)) for k, v in over_m.items()},
        },
    }


# -- the report ----------------------------------------------------------------------------
def machine() -> dict:
    import os

    import jax

    return {
        "platform": platform.platform(),
        "processor": platform.processor() or platform.machine(),
        "cpus": os.cpu_count(),
        "python": platform.python_version(),
        "jax": jax.__version__,
        "backend": jax.default_backend(),
    }


def collect(out: Path, sw: Sweep, results: dict) -> dict:
    training, tests = {}, {}
    for s in sw.setups:
        t = training_data(out, sw, s, results)
        r = results[Unit("test", s).name]
        t |= {k: r[k] for k in ("selected", "learned_score", "random_score")}
        training[s] = t
    for name in (*sw.setups, IDM):
        r = results[Unit("test", name).name]
        tests[name] = test_data(out, sw, name, r) | {"gif": r["gif"]}
    data = {"budget": sw.budget, "sweep": sw.to_dict(), "training": training, "tests": tests}
    data["train_density_min"] = float(sw.train.env.density_min)
    data["train_density_max"] = float(sw.train.env.density_max)
    data["shipped"] = {}
    for s in sw.shipped:
        r = results[Unit("shipped", s).name]
        t = test_data(out, sw, f"shipped-{s}", r)
        data["shipped"][s] = t | {"gif": r["gif"], "meta": r["shipped"]}
    return data


def shipped_label(setup: str) -> str:
    return f"{setup} (shipped)"


def ema_lag(t: dict, alpha: float = EMA_ALPHA) -> tuple[float, float]:
    """(evaluations, environment steps) by which an EMA(alpha) over the evaluations trails
    the raw curve: its mean delay (1 - alpha) / alpha evaluations, times the median
    evaluation interval."""
    steps = np.diff(np.asarray(t["env_steps"], np.float64))
    n = (1 - alpha) / alpha
    return n, n * float(np.median(steps)) if steps.size else float("nan")


def ema_title(tr: dict, sep: str = " ") -> str:
    """What the EMA figure shows and how far it lags; sep: between its two halves."""
    n, steps = ema_lag(next(iter(tr.values())))
    at = f"{steps:.2g}".replace("e+0", "e").replace("e+", "e")
    return (
        f"EMA({EMA_ALPHA:g}) over the evaluations, as the paper plots them:{sep}it trails the "
        f"raw means by (1 - {EMA_ALPHA:g}) / {EMA_ALPHA:g} = {n:.0f} evaluations ({at} "
        "environment steps here)"
    )


def _density_panels(policies) -> dict:
    """The density figures' panels: every metric for every policy, and the option setups'
    lane-change times on their own scale."""
    opts = [p for p in policies if p.split(" ")[0] in OPTION_SETUPS]
    extra = {OPTION_LANE_CHANGES: ("lane_change_time", "lane-change time (s), option setups", opts)}
    return DENSITY_METRICS | (extra if opts else {})


def figures(out: Path, data: dict) -> dict:
    """Draw every figure into out/figures; returns {figure: (file, drawn data)}."""
    from optdrive.viz import plots

    fig = out / "figures"
    tr, te = data["training"], data["tests"]
    made = {}
    lo, hi, _ = training_range(data)
    span = (lo, hi) if lo is not None and hi is not None else None

    def add(name, drawn):
        made[name] = {"file": f"figures/{name}.png", "data": drawn}

    add(
        "training_raw",
        plots.training_curves(
            {s: _curve_band(t, "env_steps", alpha=1.0) for s, t in tr.items()},
            fig / "training_raw.png",
            "env_steps",
            "environment steps per seed",
            "evaluation reward per step (raw means over E episodes)",
        ),
    )
    add(
        "training_steps",
        plots.training_curves(
            {s: _curve_band(t, "env_steps", EMA_ALPHA) for s, t in tr.items()},
            fig / "training_steps.png",
            "env_steps",
            "environment steps per seed",
            f"evaluation reward per step (EMA {EMA_ALPHA:g})",
            title=ema_title(tr, sep="\n"),
        ),
    )
    add(
        "training_wall",
        plots.training_curves(
            {s: _curve_band(t, "train_wall_s_at", alpha=1.0) for s, t in tr.items()},
            fig / "training_wall.png",
            "train_wall_s_at",
            "training wall-clock (s)",
            "evaluation reward per step (raw means over E episodes)",
        ),
    )
    add(
        "overtaking",
        plots.overtaking({p: t["overtaking"] for p, t in te.items()}, fig / "overtaking.png"),
    )
    bands = density_bands(te, data.get("seeds") or {})
    add(
        "density",
        plots.against_density(
            {p: b["series"] for p, b in bands.items()},
            _density_panels(te),
            fig / "density.png",
            span,
            band=("lo", "hi"),
            band_label=_band_legend(bands),
        ),
    )
    made["density"]["bands"] = {p: b["kind"] for p, b in bands.items()}
    act = {p: slot_shares(t) for p, t in te.items() if t.get("option_activity")}
    if act:
        add(
            "option_activity",
            plots.slot_bars(act, fig / "option_activity.png", "share of steps active"),
        )
    if data["shipped"]:  # the shipped policies beside this run's IDM/MOBIL ego
        sh = {shipped_label(s): t for s, t in data["shipped"].items()} | {IDM: te[IDM]}
        add(
            "shipped_overtaking",
            plots.overtaking(
                {p: t["overtaking"] for p, t in sh.items()}, fig / "shipped_overtaking.png"
            ),
        )
        bands = density_bands(sh, {})
        add(
            "shipped_density",
            plots.against_density(
                {p: b["series"] for p, b in bands.items()},
                _density_panels(sh),
                fig / "shipped_density.png",
                span,
                band=("lo", "hi"),
                band_label=_band_legend(bands),
            ),
        )
        made["shipped_density"]["bands"] = {p: b["kind"] for p, b in bands.items()}
    add(
        "training_time",
        plots.bars(
            {s: t["train_wall_s"] for s, t in tr.items()},
            fig / "training_time.png",
            "training wall-clock (s)",
        ),
    )
    return made


def _band_legend(bands: dict) -> str:
    kinds = {b["kind"] for b in bands.values()} - {"none"}
    if kinds == {"episodes"}:
        return "interquartile range of the test episodes"
    if kinds == {"seeds"}:
        return "lowest to highest seed's mean (reward, right lane, centre offset)"
    return "interquartile range of the episodes, or the seeds' range (see the caption)"


SEED_BAND_METRICS = ("reward_mean", "right_lane_share", "centre_offset")
"""The density metrics `optdrive test-seeds` keeps per seed (its summary in results.json)."""


def density_bands(tests: dict, seeds: dict) -> dict:
    """{policy: {"series": {metric: {"mean", "lo", "hi"}} (the density figure's lines and
    bands), "kind": "episodes" | "seeds" | "none"}}: the interquartile range of the test
    episodes where results.json has it (BAND); else, for a setup with every seed tested
    (`seeds`), the lowest to highest of its seeds' means over the same episodes (for
    SEED_BAND_METRICS); else no band."""
    out = {}
    for p, t in tests.items():
        dens = t["density"]
        series = {"densities": dens["densities"]}
        per_seed = (seeds.get(p) or {}).get("seeds") or []
        kind = "none"
        for k, v in dens.items():
            if not isinstance(v, dict) or "mean" not in v:
                continue
            series[k] = {"mean": v["mean"]}
            if BAND[0] in v:
                series[k] |= {"lo": v[BAND[0]], "hi": v[BAND[1]]}
                kind = "episodes"
            elif per_seed and k in SEED_BAND_METRICS:
                means = np.asarray([x["density"][k] for x in per_seed], np.float64)  # (S, D)
                series[k] |= {"lo": means.min(0).tolist(), "hi": means.max(0).tolist()}
                kind = "seeds" if kind == "none" else kind
        out[p] = {"series": series, "kind": kind}
    return out


def _band_caption(fig: dict | None, seeds: dict) -> str:
    """What a density figure's bands are: per policy, as `density_bands` drew them."""
    kinds = (fig or {}).get("bands") or {}
    by = {k: [("IDM/MOBIL" if p == IDM else p) for p, x in kinds.items() if x == k]
          for k in ("episodes", "seeds", "none")}  # fmt: skip
    parts = []
    if by["episodes"]:
        parts.append(
            "bands the interquartile range of the test episodes (25th to 75th percentile at "
            "each density)" + ("" if len(by["episodes"]) == len(kinds) else
                                f" for {', '.join(by['episodes'])}")
        )  # fmt: skip
    if by["seeds"]:
        n = {len((seeds.get(p) or {}).get("seeds") or []) for p in kinds if kinds[p] == "seeds"}
        parts.append(
            f"for {', '.join(by['seeds'])} the band spans the lowest to the highest of the "
            f"{'/'.join(map(str, sorted(n)))} seeds' means over the same test episodes "
            "(`optdrive test-seeds`; reward, right-lane share and lane-centre offset only: "
            "this results.json holds no per-episode quartiles)"
        )
    if by["none"]:
        parts.append(f"no band for {', '.join(by['none'])} (no per-episode quartiles kept)")
    return "lines are the means over the test episodes; " + "; ".join(parts)


def _fmt(x) -> str:
    """A table cell: 3 decimals below 1, 2 below 100, none above; n/a for a missing value."""
    if x is None or (isinstance(x, float) and not np.isfinite(x)):
        return "n/a"
    if isinstance(x, float):
        return f"{x:.0f}" if abs(x) >= 100 else f"{x:.2f}" if abs(x) >= 1 else f"{x:.3f}"
    return str(x)


def _intro(data: dict) -> str:
    sw, m = data["sweep"], data["machine"]
    t = sw["train"]
    return (
        f"{len(data['training'])} setups x {t['seeds']} seeds x {t['episodes']} episodes of "
        f"{t['episode_steps']} steps; tests: {sw['test_episodes']} episodes of "
        f"{sw['test_steps']} steps at densities {sw['test_densities']} (vehicles / km / lane) "
        f"and the overtaking benchmark. Machine: {m['processor']}, {m['cpus']} CPUs, "
        f"JAX {m['jax']} ({m['backend']}) for the report (each unit's CPU is in the last "
        f"table); executor {data['executor']}; {data['sweep_wall_s']:.0f} s running units "
        "(summed over the invocations, compilation included)."
    )


def _training_rows(tr: dict) -> list:
    rows = []
    for s, x in tr.items():
        fs = x["final_scores"]
        rows.append(
            [
                s,
                f"{x['selected']['seed']} @ {x['selected']['episode']}",
                _fmt(x["selected"]["reward_mean"]),
                _fmt(x["learned_score"]),
                _fmt(x["random_score"]),
                f"{_fmt(float(np.mean(fs)))} ({_fmt(min(fs))}..{_fmt(max(fs))})",
                f"{x['train_collisions']} / {x['eval_collisions']}",
                _fmt(x["train_wall_s"]),
            ]
        )
    return rows


def _test_rows(te: dict) -> list:
    rows = []
    for p, x in te.items():
        lc = x["lane_changes"]
        rows.append(
            [
                p,
                lc["count"],
                f"{_fmt(lc['time']['mean'])} / {_fmt(lc['time']['std'])}",
                lc.get("cut", 0),
                f"{_fmt(lc['time_uncut']['mean'])} / {_fmt(lc['time_uncut']['std'])}"
                if "time_uncut" in lc
                else "-",
                _fmt(lc["overshoot"]["max"]),
                _fmt(x["speed_change_share"]),
                x["test_collisions"],
            ]
        )
    return rows


TRAINING_HEAD = [
    "setup",
    "selected seed @ episode",
    "selection reward",
    "learned (greedy)",
    "random master",
    "score after 2/3: mean (min..max over seeds)",
    "collisions train / eval",
    "wall-clock (s)",
]
TEST_HEAD = [
    "policy",
    "lane changes",
    "lane-change time (s): mean / std",
    "cut by an unsafe termination",
    "the others (s): mean / std",
    "largest overshoot (m)",
    "speed change during lane changes",
    "test collisions",
]


TRAINING_NOTE = (
    "selection reward: the evaluation the selection rule picked; learned (greedy) and "
    "random master: the mean reward per step of the selected policy, and of a master that "
    "picks uniformly among the same open choices (continuous: a uniform action within the "
    "safety bounds), on the training traffic over the same {e} episodes: what learning "
    "added over chance under the same safety layer."
)
DENSITY_REWARD_NOTE = (
    "Mean test reward per step at each density (vehicles / km / lane; * inside the "
    "training densities), and in brackets its difference from IDM/MOBIL's on the same "
    "episodes (positive: above IDM/MOBIL)."
)


def _density_reward_table(data: dict) -> tuple[list, list]:
    """(head, rows) of the mean test reward per density, each policy beside IDM/MOBIL."""
    te = data["tests"]
    dens = te[IDM]["density"]["densities"]
    lo, hi, _ = training_range(data)
    inside = [lo is not None and hi is not None and lo <= d <= hi for d in dens]
    head = ["policy", *(f"{d:g}{'*' if i else ''}" for d, i in zip(dens, inside, strict=True))]
    ref = te[IDM]["density"]["reward_mean"]["mean"]
    rows = []
    for p, t in te.items():
        means = t["density"]["reward_mean"]["mean"]
        if p == IDM:
            rows.append(["IDM/MOBIL", *(_fmt(m) for m in means)])
            continue
        rows.append([p, *(f"{_fmt(m)} ({m - r:+.3f})" for m, r in zip(means, ref, strict=True))])
    return head, rows


def _no_overtaking(data: dict) -> str:
    """A sentence naming the policies that made no lane change on the overtaking
    benchmark (so did not pass the slower vehicle); '' when every one did."""
    none = [
        "IDM/MOBIL" if p == IDM else p
        for p, t in data["tests"].items()
        if t["overtaking"]["metrics"]["lane_changes"]["mean"] == 0
    ]
    if not none:
        return ""
    n = data["sweep"]["test_episodes"]
    who = none[0] if len(none) == 1 else ", ".join(none[:-1]) + " and " + none[-1]
    return (
        f"{who} made no lane change in any of the {n} overtaking episodes: "
        f"{'they' if len(none) > 1 else 'it'} did not overtake the slower vehicle ahead."
    )


PHASES = ("first_episode", "episodes", "evaluations", "checkpoints", "eval_params", "other")
PHASES_NOTE = (
    "Seconds of each unit's last process (a resumed unit: the process that finished it). "
    "first_episode includes compiling the training episode; evaluations include compiling "
    "the evaluation; eval_params: saving the parameters at each evaluation; other: loading, "
    "start-up and writing the final files. Test units have no phases."
)


SHIPPED_NOTE = (
    "optdrive ships the selected policy of each setup from a full paper-budget reproduction "
    "(optdrive/pretrained; `optdrive evaluate --pretrained SETUP`). They were not trained by "
    "this run: here they drive this run's tests, on its traffic and episodes, beside the "
    "IDM/MOBIL ego. The claims above judge this run's own policies only."
)


def _shipped_rows(sh: dict, densities) -> list:
    rows = []
    for s, x in sh.items():
        m = x["meta"]
        src = m["source"]
        rows.append(
            [
                shipped_label(s),
                f"{m['seed']} @ {src['selected']['episode']}",
                f"{src['budget']}, {src.get('trained_at_commit') or 'n/a'}",
                _fmt(x["overtaking"]["metrics"]["reward_mean"]["mean"]),
                *(_fmt(v) for v in x["density"]["reward_mean"]["mean"]),
                x["lane_changes"]["count"],
                x["test_collisions"],
            ]
        )
    return rows


def _phase_rows(units: dict) -> list:
    rows = []
    for name, u in units.items():
        ph = u.get("phases_s", {})
        cpu = u.get("host", {}).get("cpu", "-")
        rows.append(
            [
                name,
                cpu,
                _fmt(u["unit_wall_s"]),
                *(_fmt(ph[p]) if p in ph else "-" for p in PHASES),
            ]
        )
    return rows


CLAIMS_NOTE = (
    "Each row quotes the paper's sentence it reads (LaTeX as in the paper's source; "
    "[...] joins sentences) and says how the sentence is turned into a verdict; each "
    "threshold is a reading of the sentence's words, not of where a measurement falls "
    "(optdrive.experiments.claims says how each was set). The verdicts judge the selected "
    "policy of each setup (the paper's procedure) and, for the training rows, the seeds' "
    "scores; no row shows an interval over the seeds yet."
)
SEEDS_NOTE = (
    "Every seed of each setup was also driven on the same test episodes (`optdrive "
    "test-seeds`, seeds/ in this folder; the section 'Every seed' says which parameters "
    "each seed used and why). So each row has two verdicts: the paper's procedure (the "
    "selected policy per setup; the training rows read the point values over the seeds), "
    "and over all seeds, with a 95 % interval: holds where the interval supports the "
    "claim, does not hold where it contradicts it, inconclusive at this budget where it "
    "straddles it. Each row's method (bootstrap over seeds, unpaired between setups, paired "
    "against IDM/MOBIL) is in its last cell (optdrive.experiments.claims)."
)
CLAIMS_NOTE_SEEDS = CLAIMS_NOTE.replace("; no row shows an interval over the seeds yet.", ".")
CLAIMS_NOTE_SEEDS += " " + SEEDS_NOTE
CHOICES_NOTE = (
    "What the paper leaves open and what this reproduction chose: the paper's text on it "
    "(or silent), our value in this run, why, and whether it was decided before a run "
    "revealed its effect or after one, naming the run (docs/results/README.md and git hold "
    "the history). Two were chosen after earlier runs, to make the option policies "
    "overtake: the traffic mix and the keep-right penalty."
)


def _activity_caption(data: dict) -> str:
    tests = [t for t in data["tests"].values() if t.get("option_activity")]
    text = (
        "option activity of the selected policies by slot, longitudinal and lateral: the "
        "share of test steps each option holds that slot (single options: one option "
        "drives both directions, so a lane change counts in the lateral panel only; "
        "hybrid: its speed is continuous, no longitudinal option)"
    )
    if any(not t.get("option_activity_slots") for t in tests):
        text += (
            f"; this results.json predates the record by slot, so emergency and maintain, "
            f"which both slots hold, are shown as recorded, active in {POOLED_SLOT.split(' (')[0]}"
        )
    return text


def _claim_row(c: dict) -> list:
    """A claims-table row with the verdict over all seeds beside the paper procedure's."""
    u = c.get("uncertainty", {})
    n = u.get("n_seeds")
    seeds = ""
    if isinstance(n, dict) and n:
        counts = sorted(set(n.values()))
        seeds = f" ({'/'.join(str(k) for k in counts)} seeds per setup)"
    how = c["test"]
    if u.get("method") and u["method"] != "none":
        how += f". Over all seeds: {u['method']}"
    return [
        c["claim"],
        c.get("paper", "-"),
        c["measured"],
        c.get("verdict_paper", c["verdict"]),
        u.get("text", "-") + seeds,
        c["verdict"],
        how,
    ]


def _seed_blocks(seeds: dict) -> list:
    """The section on every seed's tests: which parameters each seed used, and why."""
    rows, checks = [], []
    for setup, x in seeds.items():
        if setup == IDM:
            continue
        for s in x["seeds"]:
            pick, tested = s["pick"], s["tested"]
            rows.append(
                [
                    setup,
                    f"{s['seed']}{' (selected)' if s['selected'] else ''}",
                    f"{pick['episode']} ({_fmt(pick['reward_mean'])})",
                    f"{tested['episode']} ({tested['file']})",
                    "its own pick" if s["own"] and not s["why"] else s["why"],
                    _fmt(float(np.nanmean(s["density"]["reward_mean"]))),
                ]
            )
        checks.append(_check_text(setup, x.get("check", {})))
    if IDM in seeds:
        checks.append(_check_text(IDM, seeds[IDM].get("check", {})))
    substituted = sum(not s["own"] for x in seeds.values() for s in x.get("seeds", []))
    text = (
        "Every seed of each setup on the test episodes of the selected policies (the same "
        "keys, densities, episodes and steps; seeds/<setup>.json). The parameters per seed: "
        "the selection rule applied to that seed alone (its best evaluation after 2/3 of "
        "training); where the folder does not keep them (an archive from before each seed's "
        "pick was kept), the best of its evaluations after 2/3 of training among those it "
        f"keeps, as the last column but one says ({substituted} seeds). "
    )
    text += "Checks against the test units: " + "; ".join(checks) + "."
    return [
        ("h", 2, "Every seed"),
        ("p", text),
        (
            "table",
            [
                "setup",
                "seed",
                "own pick: episode (evaluation reward)",
                "tested: episode (file)",
                "why another",
                "mean test reward over the densities",
            ],
            rows,
        ),
    ]


def _check_text(name: str, check: dict) -> str:
    diff = check.get("max_abs_diff")
    if diff is None or (isinstance(diff, float) and not np.isfinite(diff)):
        return f"{name}: not checked ({check.get('why', 'no test unit')})"
    who = f"seed {check['seed']}" if "seed" in check else "IDM/MOBIL"
    same = "the same as" if diff == 0 else f"differs by up to {diff:.2g} from"
    return f"{name} ({who}): mean reward per density {same} its test unit's"


def blocks(data: dict) -> list:
    """The report as blocks: ('h', level, text), ('p', text), ('table', head, rows) or
    ('img', file, alt); markdown and HTML are rendered from the same blocks."""
    tr, te = data["training"], data["tests"]
    claim_rows = [
        [c["claim"], c.get("paper", "-"), c["measured"], c["verdict"], c["test"]]
        for c in data["claims"]
    ]
    claim_head = ["claim", "the paper's sentence", "measured", "verdict", "how it is judged"]
    with_seeds = any("uncertainty" in c for c in data["claims"])
    if with_seeds:
        claim_rows = [_claim_row(c) for c in data["claims"]]
        claim_head = [
            "claim",
            "the paper's sentence",
            "measured (the paper's procedure)",
            "verdict (the paper's procedure)",
            "over all seeds: mean [95 % interval]",
            "verdict over all seeds",
            "how it is judged",
        ]
    choice_rows = [
        [c["name"], c["paper"], c["ours"], c["why"], c["decided"], c["run"]]
        for c in data.get("choices", [])
    ]
    lo, hi, src = training_range(data)
    span = (
        f"the shaded span marks the training densities ({lo:g} to {hi:g})"
        if lo is not None and hi is not None
        else f"the training densities are not marked: {src}"
    )
    lag = ema_title(tr)

    def caption(p):
        if p not in tr:
            return "IDM/MOBIL reference ego on the overtaking benchmark"
        sel = tr[p]["selected"]
        return (
            f"{p}: the selected policy (seed {sel['seed']}, evaluation after episode "
            f"{sel['episode']}) on the overtaking benchmark, real time"
        )

    gifs = [("img", x["gif"], caption(p)) for p, x in te.items()]
    b = [
        ("h", 1, f"optdrive reproduction ({data['budget']} budget)"),
        ("p", _intro(data)),
        ("h", 2, "Claims of the paper"),
        ("p", CLAIMS_NOTE_SEEDS if with_seeds else CLAIMS_NOTE),
        ("table", claim_head, claim_rows),
        ("h", 2, "Choices the paper leaves open"),
        ("p", CHOICES_NOTE),
        ("table", ["choice", "the paper", "ours", "why", "decided", "run"], choice_rows),
        ("h", 2, "Training"),
        ("table", TRAINING_HEAD, _training_rows(tr)),
        ("p", TRAINING_NOTE.format(e=data["sweep"]["test_episodes"])),
        (
            "img",
            "figures/training_raw.png",
            "evaluation reward against environment steps: the raw mean over each seed's "
            "evaluation episodes; line: mean over seeds, band: lowest to highest seed (the "
            "curves the convergence claim reads)",
        ),
        (
            "img",
            "figures/training_steps.png",
            f"the same, smoothed as in the paper's figure: {lag}, so it still rises where "
            "the raw means have settled",
        ),
        (
            "img",
            "figures/training_wall.png",
            "evaluation reward against wall-clock (raw means; band: lowest to highest seed)",
        ),
        ("img", "figures/training_time.png", "training time per setup"),
        ("h", 2, "Overtaking benchmark"),
        *(("p", x) for x in [_no_overtaking(data)] if x),
        ("img", "figures/overtaking.png", "lateral position and speed while overtaking"),
        *gifs,
        ("h", 2, "Tests across traffic densities"),
        (
            "img",
            "figures/density.png",
            "test metrics against density: "
            f"{_band_caption(data['figures'].get('density'), data.get('seeds') or {})}; "
            f"{span}; the last panel shows the option setups' lane-change times on a scale "
            "of their own",
        ),
        ("p", DENSITY_REWARD_NOTE),
        ("table", *_density_reward_table(data)),
        ("table", TEST_HEAD, _test_rows(te)),
    ]
    if "option_activity" in data["figures"]:
        b.append(("img", "figures/option_activity.png", _activity_caption(data)))
    if data["shipped"]:
        dens = data["sweep"]["test_densities"]
        b += [
            ("h", 2, "Shipped policies (paper budget, not trained by this run)"),
            ("p", SHIPPED_NOTE),
            (
                "table",
                [
                    "policy",
                    "seed @ episode",
                    "trained: budget, commit",
                    "overtaking reward",
                    *(f"reward at {d:g}" for d in dens),
                    "lane changes",
                    "test collisions",
                ],
                _shipped_rows(data["shipped"], dens),
            ),
            (
                "img",
                "figures/shipped_overtaking.png",
                "the shipped policies and the IDM/MOBIL ego on the overtaking benchmark",
            ),
            (
                "img",
                "figures/shipped_density.png",
                "the shipped policies and the IDM/MOBIL ego across densities: "
                f"{_band_caption(data['figures'].get('shipped_density'), {})}; {span}",
            ),
            *(
                (
                    "img",
                    x["gif"],
                    f"{shipped_label(s)}: seed {x['meta']['seed']} of the "
                    f"{x['meta']['source']['budget']}-budget run, on the overtaking benchmark",
                )
                for s, x in data["shipped"].items()
            ),
        ]
    if data.get("seeds"):
        b += _seed_blocks(data["seeds"])
    b += [
        ("h", 2, "Wall-clock by unit and phase"),
        ("p", PHASES_NOTE),
        ("table", ["unit", "CPU", "wall (s)", *PHASES], _phase_rows(data["units"])),
        ("p", "Every number here is in results.json, with the data each figure drew."),
    ]
    return b


def to_markdown(bl: list) -> str:
    out = []
    for x in bl:
        if x[0] == "h":
            out.append("#" * x[1] + " " + x[2])
        elif x[0] == "p":
            out.append(x[1])
        elif x[0] == "img":
            out.append(f"![{x[2]}]({x[1]})")
        else:
            head, rows = x[1], x[2]
            out.append("| " + " | ".join(head) + " |")
            out.append("|" + "---|" * len(head))
            out += ["| " + " | ".join(str(c) for c in r) + " |" for r in rows]
        out.append("")
    return "\n".join(out)


STYLE = (
    "body{font-family:sans-serif;max-width:1000px;margin:auto}"
    "table{border-collapse:collapse}td,th{border:1px solid #ccc;padding:3px 6px}"
    "img{max-width:100%}"
)


def to_html(bl: list) -> str:
    import re

    e = html.escape
    body = []
    for x in bl:
        if x[0] == "h":
            body.append(f"<h{x[1]}>{e(x[2])}</h{x[1]}>")
        elif x[0] == "p":
            text = re.sub(
                r"!\[([^\]]*)\]\(([^)]+)\)",
                lambda m: f'<img src="{e(m[2])}" alt="{e(m[1])}" width="320">',
                e(x[1]),
            )
            body.append(f"<p>{text}</p>")
        elif x[0] == "img":
            img = f'<img src="{e(x[1])}" alt="{e(x[2])}">'
            body.append(f"<figure>{img}<figcaption>{e(x[2])}</figcaption></figure>")
        else:
            rows = "".join(
                "<tr>" + "".join(f"<td>{e(str(c))}</td>" for c in r) + "</tr>" for r in x[2]
            )
            head = "".join(f"<th>{e(h)}</th>" for h in x[1])
            body.append(f"<table><thead><tr>{head}</tr></thead><tbody>{rows}</tbody></table>")
    head = f"<meta charset='utf-8'><title>optdrive report</title><style>{STYLE}</style>"
    return f"<!doctype html><html><head>{head}</head><body>{''.join(body)}</body></html>\n"


def sweep_span(out: Path) -> float:
    """Seconds the sweep's invocations spent running units: per invocation (a run of
    consecutive log events of one parent process), from its first event to its last,
    summed; a sweep done in parts does not count the time between them."""
    events = [json.loads(x) for x in (out / "units" / "log.jsonl").read_text().splitlines()]
    events.sort(key=lambda e: e["time"])
    total, first, last, pid = 0.0, None, None, None
    for e in events:
        if e["pid"] != pid:
            total += (last - first) if first is not None else 0.0
            first, pid = e["time"], e["pid"]
        last = e["time"]
    return total + ((last - first) if first is not None else 0.0)


def write_report(
    out: Path, sw: Sweep, results: dict, invocation_wall_s: float, executor: str
) -> dict:
    data = collect(out, sw, results)
    add_seeds(out, data)
    data |= {"machine": machine(), "executor": executor, "invocation_wall_s": invocation_wall_s}
    data["sweep_wall_s"] = sweep_span(out)
    data["units"] = {
        k: {"unit_wall_s": v["unit_wall_s"]}
        | ({"host": v["host"]} if "host" in v else {})
        | ({"phases_s": v["summary"]["phases_s"]} if "phases_s" in v.get("summary", {}) else {})
        for k, v in results.items()
    }
    return _render(out, data)


def _nan(x):
    """The inverse of _finite for numbers: None (a NaN written as JSON null) reads as NaN."""
    if isinstance(x, dict):
        return {k: _nan(v) for k, v in x.items()}
    if isinstance(x, list):
        return [_nan(v) for v in x]
    return float("nan") if x is None else x


RESULTS_KEYS = ("sweep", "training", "tests", "units", "figures")
"""What every results.json holds (redraw refuses a file without them)."""


def redraw(out: Path) -> dict:
    """Redraw the claims, the choices, the figures, report.md and report.html of a
    finished sweep from its results.json alone, e.g. an archive without the test traces,
    after a change to the claims or the report. Nothing is measured again: every other
    number of results.json is kept as it is (the machine and wall-clock of the run that
    measured them). One addition: a test written before the option activity was recorded
    by slot gets it counted from its stored traces, where the folder still has them and
    they give the recorded pooled activity (`add_option_slots`). Another: where the
    folder has every seed's tests (seeds/, `optdrive test-seeds`), results.json gets their
    per-seed values ("seeds") and each claim its interval and its verdict over all seeds
    (`add_seeds`; experiments.claims)."""
    path = Path(out) / "results.json"
    if not path.exists():
        raise ValueError(f"{out}: no results.json to redraw the report from")
    data = _nan(read_json(path))
    missing = [k for k in RESULTS_KEYS if k not in data] if isinstance(data, dict) else None
    if missing is None or missing:
        raise ValueError(f"{path}: not a reproduction's results (no {missing or 'object'})")
    try:
        add_option_slots(Path(out), data)
        add_seeds(Path(out), data)
        add_quartiles(Path(out), data)
        return _render(Path(out), data)
    except (KeyError, TypeError) as e:  # a field missing or of the wrong type, deeper in
        raise ValueError(f"{path}: cannot redraw from it ({type(e).__name__}: {e})") from e


def add_seeds(out: Path, data: dict) -> bool:
    """data["seeds"]: every seed's tests (`optdrive test-seeds`) summarised from
    out/seeds/*.json where the folder has them (the claims then add their intervals);
    without the files, a results.json that already holds them keeps them. Returns
    whether data has them."""
    from optdrive.experiments import seeds

    raw = seeds.load(out)
    if raw:
        got = seeds.summarise(raw, data)
        if got:
            data["seeds"] = got
    return bool(data.get("seeds"))


def add_quartiles(out: Path, data: dict) -> list[str]:
    """Fill in the density quartiles (BAND) of the tests (and shipped policies' tests)
    recorded without them, counted from the test unit's traces where `out` still has
    them and they give the mean reward per density results.json recorded; returns the
    policies filled in."""
    entries = [(f"test-{p}", p, t) for p, t in data.get("tests", {}).items()]
    shipped = data.get("shipped", {})
    entries += [(f"test-shipped-{s}", f"shipped-{s}", t) for s, t in shipped.items()]
    done = []
    for unit, name, t in entries:
        dens = t["density"]
        if BAND[0] in dens["reward_mean"]:
            continue
        meta = out / "units" / f"{unit}.json"
        rel = json.loads(meta.read_text())["traces"] if meta.exists() else None
        if rel is None or not (out / rel).exists():
            continue
        # the unit's record, as test_data reads it: relative to `out`
        fresh = test_data(out, Sweep.from_dict(data["sweep"]), name, {"traces": rel})["density"]
        if not np.allclose(
            fresh["reward_mean"]["mean"], dens["reward_mean"]["mean"], 0, 1e-9, equal_nan=True
        ):
            continue  # not the traces these numbers came from
        for k, v in dens.items():
            if isinstance(v, dict) and k in fresh:
                v |= {q: fresh[k][q] for q in BAND}
        done.append(name)
    return done


def add_option_slots(out: Path, data: dict) -> list[str]:
    """Fill in `option_activity_slots` of the tests (and the shipped policies' tests) that
    have option activity but no record by slot, counted from the test unit's traces
    (units/<unit>.json names them) where they are still in `out` and their pooled
    activity is the one results.json recorded; returns the policies filled in."""
    entries = [(f"test-{p}", p, t) for p, t in data.get("tests", {}).items()]
    shipped = data.get("shipped", {})
    entries += [(f"test-shipped-{s}", shipped_label(s), t) for s, t in shipped.items()]
    done = []
    for unit, label, t in entries:
        if not t.get("option_activity") or t.get("option_activity_slots"):
            continue
        meta = out / "units" / f"{unit}.json"
        traces = out / json.loads(meta.read_text())["traces"] if meta.exists() else None
        if traces is None or not traces.exists():
            continue
        with np.load(traces) as z:
            tr = SimpleNamespace(**{k: z[f"density/{k}"] for k in ("lon", "lat", "alive")})
        pooled = M.option_activity(tr)
        if pooled.keys() != t["option_activity"].keys() or not np.allclose(
            [pooled[k] for k in pooled],
            [t["option_activity"][k] for k in pooled],
            rtol=0,
            atol=1e-12,
        ):
            continue  # not the traces these numbers came from
        t["option_activity_slots"] = option_slots(tr.lon, tr.lat, tr.alive)
        done.append(label)
    return done


def _render(out: Path, data: dict) -> dict:
    """Judge the claims, draw the figures, write results.json, report.md, report.html."""
    from optdrive.train.checkpoint import atomic_write_text

    data["claims"] = claims(data)  # this run's policies only: shipped ones are apart
    data["choices"] = choices(data)
    data["figures"] = figures(out, data)
    data = _finite(data)
    bl = blocks(data)
    atomic_write_text(out / "results.json", json.dumps(data, indent=1))
    atomic_write_text(out / "report.md", to_markdown(bl))
    atomic_write_text(out / "report.html", to_html(bl))
    return data
