"""Every seed's policy of each setup on the tests' episodes (issue 39, point 1).

    optdrive test-seeds DIR [--workers N] [--which selected|final]

A sweep's test unit drives one policy per setup: the selected seed at its selected
evaluation (the paper's procedure). This step drives every seed of each setup of a
finished (or archived) sweep folder DIR on exactly the same tests: the keys of
`units.sweep_test_keys(test_seed)`, the sweep's test densities (the traffic's arrays sized
for all of them, as the test units do), episodes, steps and overtaking benchmark, under
the training traffic. All seeds of a seed group run in one compiled program (the rollout
vmapped over the seed axis of the learner states: `GreedyPolicy` takes them as its
params), which every group of the setup reuses. The IDM/MOBIL ego is driven once more
on the same episodes (the test unit's own programs), so that a claim against it can be
paired episode by episode. Each policy is written to DIR/seeds/<setup>.json (and
DIR/seeds/idm.json) atomically; a rerun skips the files already there, so an interrupted
run resumes per setup.

Which parameters per seed (`seed_choices`):
- `--which selected` (default): the paper's selection rule applied to that seed alone,
  its best evaluation at or after 2/3 of training (`train.trained.select_best` over its
  own rows of eval.csv). A full run directory keeps params/ at every evaluation, so each
  seed's own pick is there. An archive from before each seed's pick was kept
  (experiments/archive.py) holds only the episode the setup's selection picked and
  final.npz; a seed whose own pick is missing is tested at the best of its own
  evaluations after 2/3 of training among the episodes whose parameters the folder holds
  (the same rule over what exists), and its record says so ("own": false, "why").
- `--which final`: every seed's final parameters (final.npz, the last evaluation).
Nothing is substituted silently: each seed's record names the episode tested, the file,
its own pick and why they differ; the report shows the table.

A seed's record (seeds/<setup>.json "seeds"): seed (global), group, index (in its group),
selected (the setup's selected seed), pick {episode, reward_mean} (its own selection),
tested {episode, file, reward_mean}, own, why; then what the claims read, per test
density the per-episode values (D, E) of SEED_METRICS; lane changes (times, overshoots,
cut) per density and on the overtaking benchmark; the speed-change share (option setups
with both slots); test collisions; and on the overtaking benchmark the per-episode
reward and the first episode's t, d, v (the traces the velocity claim reads). "check"
compares the selected seed's (and IDM/MOBIL's) mean reward per density with the test
unit's in DIR/results.json: the same episodes and parameters give the same numbers.
"""

from __future__ import annotations

import json
import math
import os
import time
from pathlib import Path

import numpy as np

from optdrive.experiments.config import IDM, Sweep
from optdrive.experiments.units import TRAIN_DIR, load_sweep, run_dir, select
from optdrive.runtime.files import read_json

SEEDS_DIR = "seeds"
WHICH = ("selected", "final")
SEED_METRICS = (
    "reward_mean",
    "right_lane_share",
    "centre_offset",
    "speed_mean",
    "lane_changes",
    "collisions",
)
"""Per-episode metrics kept per test density (rollout.metrics.episode_metrics)."""
SELECTION_FRAC = 2 / 3  # train.trained.select_best's default: the paper's rule


def seeds_file(out: Path, name: str) -> Path:
    return Path(out) / SEEDS_DIR / f"{name}.json"


# -- which parameters per seed ---------------------------------------------------------------
def kept_episodes(d: Path) -> dict[int, str]:
    """{episode: file relative to the run directory `d`} of the parameters it holds:
    params/epNNNN.npz, and final.npz at the episode its meta records (its last evaluation;
    a params file of the same episode is preferred, the file the test unit loads)."""
    from optdrive.train.checkpoint import read_meta

    d = Path(d)
    out = {}
    final = d / "final.npz"
    if final.exists():
        out[int(read_meta(final)["episode"])] = "final.npz"
    for p in sorted((d / "params").glob("ep*.npz")):
        if p.stem[2:].isdigit():
            out[int(p.stem[2:])] = f"params/{p.name}"
    return out


def _best(rows: list[dict]) -> dict | None:
    """The rule of select_best over one seed's rows: the highest reward_mean, earliest
    episode on a tie; None without a finite one."""
    cands = [r for r in rows if np.isfinite(r["reward_mean"])]
    if not cands:
        return None
    r = max(cands, key=lambda r: (r["reward_mean"], -r["episode"]))
    return {"episode": int(r["episode"]), "reward_mean": float(r["reward_mean"])}


def own_picks(out: Path, sw: Sweep, setup: str) -> dict[int, dict]:
    """{global seed: {group, index, episode, reward_mean}}: the selection rule applied
    to each seed of `setup` alone (its best evaluation after 2/3 of training)."""
    from optdrive.train.logs import read_csv

    start = math.ceil(SELECTION_FRAC * sw.train.episodes - 1e-9)
    picks = {}
    for g in range(sw.seed_groups):
        rows = read_csv(run_dir(out, setup, g) / "eval.csv")
        for i, seed in enumerate(sw.group_seeds(g)):
            mine = [r for r in rows if int(r["seed"]) == i and r["episode"] >= start]
            best = _best(mine)
            if best is None:
                raise ValueError(
                    f"{run_dir(out, setup, g)}: seed {seed} has no evaluation at or after "
                    f"episode {start} (is its training finished?)"
                )
            picks[seed] = {"group": g, "index": i, **best}
    return picks


def seed_choices(out: Path, sw: Sweep, setup: str, which: str = "selected") -> list[dict]:
    """Per seed of `setup` (global order): which parameters are tested and why (module
    docstring): {seed, group, index, selected, pick, tested {episode, file, reward_mean},
    own, why}."""
    from optdrive.train.logs import read_csv

    if which not in WHICH:
        raise ValueError(f"which={which!r}: one of {WHICH}")
    out = Path(out)
    start = math.ceil(SELECTION_FRAC * sw.train.episodes - 1e-9)
    chosen = select(out, sw, setup)["seed"]
    picks = own_picks(out, sw, setup)
    rows_of = {g: read_csv(run_dir(out, setup, g) / "eval.csv") for g in range(sw.seed_groups)}
    result = []
    for seed, p in picks.items():
        g, i = p["group"], p["index"]
        d = run_dir(out, setup, g)
        kept = kept_episodes(d)
        mine = {int(r["episode"]): float(r["reward_mean"]) for r in rows_of[g] if r["seed"] == i}
        pick = {"episode": p["episode"], "reward_mean": p["reward_mean"]}
        if which == "final":
            if "final.npz" not in kept.values():
                raise ValueError(f"{d}: no final.npz (is the training finished?)")
            ep = next(e for e, f in kept.items() if f == "final.npz")
            file, why = "final.npz", f"--which final: the final parameters (episode {ep})"
        elif p["episode"] in kept:
            ep, file, why = p["episode"], kept[p["episode"]], ""
        else:
            late = {e: v for e, v in mine.items() if e >= start and e in kept and np.isfinite(v)}
            if not late:
                raise ValueError(
                    f"{d}: seed {seed}'s own pick, episode {p['episode']}, is not in the "
                    f"folder, nor are the parameters of any of its evaluations after episode "
                    f"{start}"
                )
            ep = max(late, key=lambda e: (late[e], -e))
            file = kept[ep]
            why = (
                f"its own pick, episode {p['episode']}, is not in the folder (it keeps "
                f"episodes {sorted(kept)}); tested at episode {ep}, the best of its "
                f"evaluations after 2/3 of training among those kept"
            )
        result.append(
            {
                "seed": seed,
                "group": g,
                "index": i,
                "selected": seed == chosen,
                "pick": pick,
                "tested": {
                    "episode": ep,
                    "file": str(Path(TRAIN_DIR) / d.name / file),
                    "reward_mean": mine.get(ep, float("nan")),
                },
                "own": ep == p["episode"],
                "why": why,
            }
        )
    return result


def load_seed_params(out: Path, sw: Sweep, setup: str, choices: list[dict]):
    """{group: TrainedRun holding that group's seeds in `choices` (leading axis in the
    order of `choices`), each seed's parameters from its tested file}."""
    import dataclasses

    import jax

    from optdrive.train.trained import TrainedRun

    runs = {}
    for g in sorted({c["group"] for c in choices}):
        mine = [c for c in choices if c["group"] == g]
        loaded = {}
        for c in mine:
            file = c["tested"]["file"]
            if file not in loaded:
                which = "final" if file.endswith("final.npz") else str(c["tested"]["episode"])
                loaded[file] = TrainedRun.load(run_dir(out, setup, g), which)
        parts = [loaded[c["tested"]["file"]].seed_params(c["index"]) for c in mine]
        params = jax.tree_util.tree_map(lambda *xs: np.stack(xs), *parts)
        first = next(iter(loaded.values()))
        runs[g] = dataclasses.replace(first, params=params, seeds=[c["index"] for c in mine])
    return runs


# -- driving ---------------------------------------------------------------------------------
def _envs(sw: Sweep, params, mode: str):
    """(overtaking env, density env) of the test units (units._run_tests)."""
    import dataclasses

    from optdrive.experiments import drive

    c = sw.train
    over = drive.scenario_env(dataclasses.replace(c.sim, scenario="overtaking"), params, mode)
    dens = drive.scenario_env(drive.density_sim(c.sim, sw.test_densities), params, mode)
    return over, dens


def seed_drivers(sw: Sweep, run):
    """drive(params) -> (overtaking (S, E, T), density (S, D, E, T)) Trajectories of the
    learner states `params` (leading axis S: seeds of `run`'s setup, a TrainedRun) on the
    sweep's tests: the test unit's rollouts (units._run_tests) vmapped over the seed axis
    of the policy's params, one compiled program per test for all the seeds; every seed
    group of the setup (the same shapes) reuses them."""
    import jax

    from optdrive.experiments.units import sweep_test_keys
    from optdrive.rollout import rollouts
    from optdrive.sim.config import fixed_density

    over, dens = _envs(sw, run.env_params(), run.config.setup)  # as the test unit's
    policy, n = run.policy, sw.test_episodes
    k_over, k_dens = sweep_test_keys(sw.test_seed)

    def overtaking(key, pp):
        return rollouts(over, policy, key, sw.overtaking_steps, n, policy_params=pp)

    def at(p, pp):
        return rollouts(dens, policy, k_dens, sw.test_steps, n, params=p, policy_params=pp)

    dparams = jax.vmap(fixed_density, (None, 0))(
        dens.default_params, np.asarray(sw.test_densities, np.float32)
    )
    run_over = jax.jit(jax.vmap(overtaking, (None, 0)))
    run_dens = jax.jit(jax.vmap(jax.vmap(at, (0, None)), (None, 0)))

    def drive(params):
        got = run_over(k_over, params), run_dens(dparams, params)
        return jax.tree_util.tree_map(np.asarray, got)

    return drive


def drive_idm(sw: Sweep) -> tuple:
    """(overtaking (E, T), density (D, E, T)) of the IDM/MOBIL ego: the test unit's own
    programs (units._test_idm), on the same episodes."""
    from optdrive.experiments import drive
    from optdrive.experiments.units import sweep_test_keys
    from optdrive.rollout import IDMPolicy

    over, dens = _envs(sw, sw.train.env_params(), "continuous")
    k_over, k_dens = sweep_test_keys(sw.test_seed)
    n = sw.test_episodes
    # keep_states as the test unit (the same program, found in a compilation cache)
    tr_over = drive.trace_scenario(over, IDMPolicy(over.env), sw.overtaking_steps, n, k_over,
                                   None, True)  # fmt: skip
    tr_dens = drive.trace_densities(
        dens, IDMPolicy(dens.env), sw.test_densities, sw.test_steps, n, k_dens, None
    )
    return tr_over.replace(states=None), tr_dens


def _num(x) -> float | None:
    x = float(x)
    return x if np.isfinite(x) else None


def _nums(a) -> list:
    a = np.asarray(a, np.float64)
    if a.ndim == 0:
        return _num(a)
    return [_nums(x) for x in a]


def record(sw: Sweep, tr_over, tr_dens) -> dict:
    """What the claims read of one policy's tests: Trajectories overtaking (E, T) and
    density (D, E, T) (the module docstring lists the fields)."""
    import jax

    from optdrive.rollout import metrics as M
    from optdrive.sim.road import make_road

    sim = sw.train.sim
    road, dt, dmax = make_road(sim), sim.dt, sim.d_max
    per = {k: np.asarray(v) for k, v in M.episode_metrics(tr_dens, road, dt, dmax).items()}
    lanes = []
    for i in range(len(sw.test_densities)):
        lc = M.lane_change_stats(jax.tree_util.tree_map(lambda x, i=i: x[i], tr_dens), road, dt)
        lanes.append({k: lc[k] for k in ("times", "overshoots", "cut")})
    lc_o = M.lane_change_stats(tr_over, road, dt)
    over_m = M.episode_metrics(tr_over, road, dt, dmax)
    alive = np.asarray(tr_over.alive[0], bool)
    share = M.speed_change_during_lane_change(tr_dens)
    return {
        "density": {
            "densities": list(sw.test_densities),
            **{k: _nums(per[k]) for k in SEED_METRICS},
            "lane_changes_events": lanes,
        },
        "speed_change_share": _num(share),
        "test_collisions": int(
            np.asarray(tr_dens.collision).sum() + np.asarray(tr_over.collision).sum()
        ),
        "overtaking": {
            "reward_mean": _nums(over_m["reward_mean"]),
            "lane_changes_events": {k: lc_o[k] for k in ("times", "overshoots", "cut")},
            "t": (np.flatnonzero(alive) * dt + dt).tolist(),
            "d": np.asarray(tr_over.d[0])[alive].tolist(),
            "v": np.asarray(tr_over.v[0])[alive].tolist(),
        },
    }


def _check(out: Path, name: str, rec: dict) -> dict:
    """The mean reward per density of `rec` against the test unit's in results.json."""
    from optdrive.rollout.metrics import summary

    path = Path(out) / "results.json"
    against = f"results.json tests.{name}.density.reward_mean.mean"
    if not path.exists():
        return {"against": against, "max_abs_diff": None, "why": "no results.json"}
    test = json.loads(path.read_text()).get("tests", {}).get(name)
    if test is None:
        return {"against": against, "max_abs_diff": None, "why": f"no test of {name}"}
    theirs = np.asarray(test["density"]["reward_mean"]["mean"], np.float64)
    mine = np.asarray([summary(x)["mean"] for x in rec["density"]["reward_mean"]])
    diff = float(np.max(np.abs(mine - theirs)))
    return {"against": against, "max_abs_diff": diff, "equal": diff == 0.0}


def _header(sw: Sweep, name: str, which: str) -> dict:
    from optdrive.experiments.provenance import code_commit
    from optdrive.experiments.units import host

    return {
        "policy": name,
        "which": which,
        "tests": {
            "test_seed": sw.test_seed,
            "test_densities": list(sw.test_densities),
            "test_episodes": sw.test_episodes,
            "test_steps": sw.test_steps,
            "overtaking_steps": sw.overtaking_steps,
        },
        "commit": code_commit(),
        "host": host(),
    }


def run_job(out: str, name: str, which: str, compile_cache: str | None = None) -> dict:
    """Drive `name` (a setup, or idm) on the tests of the sweep in `out` and write
    seeds/<name>.json; returns {"policy", "wall_s"}. Runs in a worker process."""
    from optdrive import runtime
    from optdrive.runtime.files import atomic_write_text

    runtime.configure(compile_cache=compile_cache)
    out, t0 = Path(out), time.perf_counter()
    sw = load_sweep(out)
    doc = _header(sw, name, which)
    if name == IDM:
        rec = record(sw, *drive_idm(sw))
        doc |= rec | {"check": _check(out, IDM, rec)}
    else:
        choices = seed_choices(out, sw, name, which)
        seeds, drive = [], None
        for g, run in load_seed_params(out, sw, name, choices).items():
            drive = drive or seed_drivers(sw, run)  # one compilation for every group
            tr_over, tr_dens = drive(run.params)
            mine = [c for c in choices if c["group"] == g]
            for k, c in enumerate(mine):
                one = _slice(tr_over, k), _slice(tr_dens, k)
                seeds.append(c | record(sw, *one))
        sel = next(s for s in seeds if s["selected"])
        doc |= {"seeds": seeds, "check": _check(out, name, sel) | {"seed": sel["seed"]}}
    doc["wall_s"] = time.perf_counter() - t0
    path = seeds_file(out, name)
    path.parent.mkdir(parents=True, exist_ok=True)
    atomic_write_text(path, json.dumps(compact(doc)))
    return {"policy": name, "wall_s": doc["wall_s"]}


def compact(x, digits: int = 9):
    """`x` (JSON-able) with every float to `digits` significant digits. The traces are
    float32, which 9 digits give back exactly, and the per-episode means of them float64,
    kept to 1e-9 relative (beyond the float32 rewards' own ~6e-8); JSON otherwise spells
    each with up to 17 digits (the per-episode files of a 10-seed run were nearly twice
    as large). The selected seed's check against its test unit runs before this."""
    if isinstance(x, float):
        return float(f"{x:.{digits}g}")
    if isinstance(x, dict):
        return {k: compact(v, digits) for k, v in x.items()}
    if isinstance(x, list | tuple):
        return [compact(v, digits) for v in x]
    return x


def _slice(tr, k: int):
    import jax

    return jax.tree_util.tree_map(lambda x: x[k], tr)


def _done(out: Path, name: str, which: str) -> bool:
    """seeds/<name>.json is there for this `which` (a file for another one: an error)."""
    path = seeds_file(out, name)
    if not path.exists():
        return False
    try:
        have = json.loads(path.read_text()).get("which")
    except json.JSONDecodeError:
        raise ValueError(f"{path}: unreadable; delete it to test {name} again") from None
    if name != IDM and have != which:
        raise ValueError(
            f"{path}: holds --which {have}, not {which}; delete the file (or move "
            f"{path.parent}) to test --which {which}"
        )
    return True


def check_trained(out: Path, sw: Sweep) -> None:
    """Every training unit of the sweep in `out` left what the seeds are loaded from."""
    for s in sw.setups:
        for g in range(sw.seed_groups):
            d = run_dir(out, s, g)
            for f in ("config.json", "eval.csv", "final.npz"):
                if not (d / f).exists():
                    raise ValueError(f"{d}: no {f} (train the sweep first)")


def run_test_seeds(
    out: Path,
    workers: int = 0,
    which: str = "selected",
    compile_cache: str | None = None,
    echo=print,
) -> dict:
    """Drive every seed of each setup of the sweep in `out` (and IDM/MOBIL) on its tests;
    write out/seeds/<name>.json, skipping those already there. Returns {name: file}.
    workers: processes (0: one per core), each with single-threaded XLA like the sweep's
    units; compile_cache: a folder for JAX's persistent compilation cache (None: none)."""
    from optdrive.experiments.executors import check_workers, make_executor

    out = Path(out)
    check_workers(workers)
    if which not in WHICH:
        raise ValueError(f"which={which!r}: one of {WHICH}")
    sw = load_sweep(out)
    check_trained(out, sw)
    names = [IDM, *sw.setups]
    todo = [n for n in names if not _done(out, n, which)]
    echo(f"{out}: {len(names) - len(todo)} of {len(names)} policies tested, {len(todo)} to run")
    if todo:
        ex = make_executor("local", workers=min(workers or os.cpu_count() or 1, len(todo)))
        stopped = False
        try:
            handles = {ex.submit(run_job, str(out), n, which, compile_cache): n for n in todo}
            pending = list(handles)
            while pending:
                done, pending = ex.wait(pending)
                for h in done:
                    r = ex.result(h)
                    echo(f"  done {r['policy']} ({r['wall_s']:.0f} s)")
        except KeyboardInterrupt:
            stopped = True
            ex.terminate()
            raise
        finally:
            if not stopped:
                ex.close()
    return {n: str(seeds_file(out, n)) for n in names}


# -- what the report reads -------------------------------------------------------------------
def load(out: Path) -> dict:
    """{name: seeds/<name>.json} of the files in out/seeds ({} without any)."""
    folder = Path(out) / SEEDS_DIR
    if not folder.is_dir():
        return {}
    got = {}
    for p in sorted(folder.glob("*.json")):
        got[p.stem] = read_json(p, hint="; delete it and rerun test-seeds")
    return got


def _mean(x) -> float:
    x = np.asarray([np.nan if v is None else v for v in x], np.float64)
    return float(np.mean(x)) if x.size else float("nan")


def _episodes(x) -> np.ndarray:
    return np.asarray([[np.nan if v is None else v for v in row] for row in x], np.float64)


def summarise(raw: dict, data: dict) -> dict:
    """The per-seed values the claims read, from the seeds files `raw` ({name: json},
    `load`) of the sweep whose report data is `data`: {setup: {which, n_seeds, episodes,
    densities, check, seeds: [...]}, "idm": {...}}; {} without an IDM/MOBIL file (the
    paired comparisons need it)."""
    from optdrive.experiments.claims import overtaking_jerk

    if IDM not in raw:
        return {}
    tests = {
        "test_seed": data["sweep"]["test_seed"],
        "test_densities": [float(x) for x in data["sweep"]["test_densities"]],
        "test_episodes": data["sweep"]["test_episodes"],
        "test_steps": data["sweep"]["test_steps"],
        "overtaking_steps": data["sweep"]["overtaking_steps"],
    }
    for name, doc in raw.items():
        if doc.get("tests") != tests:
            raise ValueError(
                f"seeds/{name}.json: made on other tests ({doc.get('tests')}) than this "
                f"sweep's ({tests}); delete seeds/ and rerun test-seeds"
            )
    idm = _episodes(raw[IDM]["density"]["reward_mean"])  # (D, E)
    out = {
        IDM: {
            "reward_mean": [_mean(x) for x in idm],
            "check": raw[IDM].get("check", {}),
        }
    }
    order = [s for s in data.get("training", {}) if s in raw]  # the sweep's setup order
    for setup in order + sorted(set(raw) - set(order) - {IDM}):
        doc = raw[setup]
        seeds = []
        for s in doc["seeds"]:
            dens = s["density"]
            rew = _episodes(dens["reward_mean"])
            events = [*dens["lane_changes_events"], s["overtaking"]["lane_changes_events"]]
            times = np.asarray([t for e in events for t in e["times"]], np.float64)
            shoots = [o for e in events for o in e["overshoots"]]
            rms, jumps, _ = overtaking_jerk(s["overtaking"])
            seeds.append(
                {
                    **{k: s[k] for k in ("seed", "group", "selected", "pick", "tested", "own")},
                    "why": s["why"],
                    "density": {
                        **{
                            k: [_mean(x) for x in dens[k]]
                            for k in ("reward_mean", "right_lane_share", "centre_offset")
                        },
                        # paired: the mean over the common episodes of policy - IDM/MOBIL
                        "reward_vs_idm": np.nanmean(rew - idm, axis=1).tolist(),
                    },
                    "lane_changes": {
                        "count": int(times.size),
                        "sum": float(times.sum()),
                        "sumsq": float((times**2).sum()),
                        "overshoot_max": float(max(shoots)) if shoots else float("nan"),
                    },
                    "speed_change_share": s["speed_change_share"],
                    "overtaking": {"rms_jerk": rms, "jumps": jumps},
                    "test_collisions": s["test_collisions"],
                    "test_episodes": int(rew.size + len(s["overtaking"]["reward_mean"])),
                }
            )
        out[setup] = {
            "file": f"{SEEDS_DIR}/{setup}.json",
            "which": doc["which"],
            "n_seeds": len(seeds),
            "episodes": tests["test_episodes"],
            "densities": tests["test_densities"],
            "commit": doc.get("commit"),
            "check": doc.get("check", {}),
            "seeds": seeds,
        }
    return out


def main(out: Path, workers: int = 0, which: str = "selected", compile_cache: str = "none"):
    """The `optdrive test-seeds` command (cli.Seeds)."""
    cache = None if compile_cache in ("", "none") else compile_cache
    files = run_test_seeds(out, workers, which, cache)
    print(f"wrote {', '.join(files.values())}; `optdrive report {out}` adds the intervals")
    return files
