"""The sweep's units of work, as plain functions an executor runs in any process.

  train-<setup>-g<k>   trains seed group k of a setup into  train/<setup>-g<k>/  (a run
                       directory: resumable on its own from its checkpoint)
  test-<setup>         selects the setup's best seed over all its groups (paper §5) and
                       drives it on the overtaking benchmark and at every test density;
                       its own random master is scored on the training traffic beside it
  test-idm             the same tests for the IDM/MOBIL ego
  test-shipped-<setup> the same tests for the policy of `setup` shipped with the package
                       (written as shipped-<setup>)
A test writes  tests/<name>.npz  (traces, see drive.py) and  gifs/<name>.gif, and as it
goes  units/<unit>.progress  (its phase and episodes done of its total, which the parent's
progress view reads: a test's density program is one compiled call, so the steps are its
phases). A finished unit writes  units/<unit>.json  last (atomically): a resumed sweep skips
those units.
"""

from __future__ import annotations

import dataclasses
import json
import time
from pathlib import Path

from optdrive.experiments.config import IDM, Sweep, Unit
from optdrive.experiments.provenance import code_commit
from optdrive.runtime.files import read_json

UNIT_DIR, TRAIN_DIR, TEST_DIR, GIF_DIR = "units", "train", "tests", "gifs"


def marker(out: Path, unit: Unit) -> Path:
    return Path(out) / UNIT_DIR / f"{unit.name}.json"


def started_marker(out: Path, unit: Unit) -> Path:
    """Written by the worker when it starts the unit (the parent cannot tell a unit a
    worker runs from one queued in the executor)."""
    return Path(out) / UNIT_DIR / f"{unit.name}.started"


def progress_file(out: Path, unit: Unit) -> Path:
    """A test unit's {phase, done, total} (episodes), rewritten at each phase."""
    return Path(out) / UNIT_DIR / f"{unit.name}.progress"


class UnitProgress:
    """Writes a test unit's progress file: `phase(name, episodes)` starts a phase of that
    many episodes (those before it are done)."""

    def __init__(self, out: Path, unit: Unit, total: int):
        self.path, self.total, self.done, self.next = progress_file(out, unit), total, 0, 0

    def phase(self, name: str, episodes: int = 0) -> None:
        from optdrive.runtime.files import atomic_write_text

        self.done = self.next
        self.next = self.done + episodes
        doc = {"phase": name, "done": self.done, "total": self.total, "time": time.time()}
        atomic_write_text(self.path, json.dumps(doc))


def episodes_of_test(sw: Sweep, unit: Unit) -> int:
    """Episodes a test unit drives: the overtaking benchmark and every test density, and
    for a learned setup its greedy and random masters on the training traffic."""
    n = sw.test_episodes * (1 + len(sw.test_densities))
    return n + 2 * sw.test_episodes if unit.kind == "test" and unit.setup != IDM else n


def finished(out: Path, unit: Unit) -> dict | None:
    """The result a finished unit left, or None."""
    path = marker(out, unit)
    if not path.exists():
        return None
    return read_json(path, "unit result", "; delete it to redo the unit")


def host() -> dict:
    """The CPU a unit ran on (a sweep done in parts may run on several machines)."""
    import os
    import platform

    cpu, flags = platform.processor() or platform.machine(), set()
    try:
        lines = Path("/proc/cpuinfo").read_text().splitlines()
    except OSError:
        lines = []
    for key, _, val in (ln.partition(":") for ln in lines):
        if key.strip() == "model name":
            cpu = val.strip()
        elif key.strip() == "flags":
            flags = set(val.split())
            break
    simd = [f for f in ("avx2", "avx512f", "amx_tile") if f in flags]  # what XLA:CPU uses
    if simd:
        cpu += f" ({', '.join(simd)})"
    return {"cpu": cpu, "cpus": os.cpu_count(), "node": platform.node()}


def run_dir(out: Path, setup: str, g: int) -> Path:
    return Path(out) / TRAIN_DIR / f"{setup}-g{g}"


def run_unit(out: str, sweep: dict, unit: Unit, compile_cache: str | None = None) -> dict:
    """Run `unit` of the sweep (given as its dict) into the folder `out`; returns its result.

    compile_cache: a folder for JAX's persistent compilation cache (None: none)."""
    from optdrive import runtime
    from optdrive.runtime.files import atomic_write_text

    runtime.configure(compile_cache=compile_cache)
    out, sw = Path(out), Sweep.from_dict(sweep)
    start = started_marker(out, unit)
    start.parent.mkdir(parents=True, exist_ok=True)
    start.write_text(json.dumps({"time": time.time()}))
    t0 = time.perf_counter()
    if unit.kind == "train":
        result = _train(out, sw, unit)
    else:
        progress = UnitProgress(out, unit, episodes_of_test(sw, unit))
        progress.phase("loading")
        if unit.kind == "shipped":
            result = _test_shipped(out, sw, unit.setup, progress)
        elif unit.setup == IDM:
            result = _test_idm(out, sw, progress)
        else:
            result = _test_learned(out, sw, unit.setup, progress)
    result = {
        "unit": unit.name,
        **result,
        "unit_wall_s": time.perf_counter() - t0,
        "commit": code_commit(),
        "host": host(),
    }
    path = marker(out, unit)
    path.parent.mkdir(parents=True, exist_ok=True)
    atomic_write_text(path, json.dumps(result, indent=2))
    return result


def _train(out: Path, sw: Sweep, unit: Unit) -> dict:
    from optdrive.train.run import train_run

    cfg = sw.train_config(unit.setup, unit.group)
    d = run_dir(out, unit.setup, unit.group)
    summary = train_run(cfg, d, resume=(d / "config.json").exists(), progress=False)
    return {"run": str(d.relative_to(out)), "summary": summary}


# -- tests ----------------------------------------------------------------------------------
def select(out: Path, sw: Sweep, setup: str) -> dict:
    """The paper's selection over every seed group of `setup`: seed (global), episode, value."""
    from optdrive.train.logs import read_csv
    from optdrive.train.trained import select_best

    rows = []
    for g in range(sw.seed_groups):
        first = sw.group_seeds(g).start
        for r in read_csv(run_dir(out, setup, g) / "eval.csv"):
            rows.append(r | {"seed": first + int(r["seed"]), "group": g})
    seed, episode, value = select_best(rows, sw.train.episodes)
    g = next(g for g in range(sw.seed_groups) if seed in sw.group_seeds(g))
    return {"seed": seed, "group": g, "episode": episode, "reward_mean": value}


def selected_run(out: Path, sw: Sweep, setup: str):
    """(selection, TrainedRun of its seed group at the selected evaluation, the seed's index in
    that run) of the paper's selection over `setup`'s seed groups."""
    from optdrive.train.trained import TrainedRun

    sel = select(out, sw, setup)
    run = TrainedRun.load(run_dir(out, setup, sel["group"]), str(sel["episode"]))
    return sel, run, sel["seed"] - sw.group_seeds(sel["group"]).start


def load_sweep(out: Path) -> Sweep:
    """The sweep a reproduce folder holds (its sweep.json)."""
    path = Path(out) / "sweep.json"
    if not path.exists():
        raise ValueError(f"sweep={out}: no sweep here (sweep.json missing)")
    try:
        return Sweep.from_dict(json.loads(path.read_text()))
    except (json.JSONDecodeError, TypeError, KeyError) as e:
        raise ValueError(f"{path}: unreadable ({e})") from None


def _save_traces(path: Path, traces: dict) -> None:
    import numpy as np

    from optdrive.runtime.files import write_synced

    path.parent.mkdir(parents=True, exist_ok=True)
    flat = {f"{part}/{k}": v for part, tr in traces.items() for k, v in tr.traces().items()}
    write_synced(path, lambda f: np.savez(f, **flat), ".npz")


def load_traces(path: Path) -> dict:
    """{'overtaking': Trajectory (E, T), 'density': Trajectory (D, E, T)} of a test unit."""
    import numpy as np

    from optdrive.rollout import Trajectory

    parts: dict = {}
    with np.load(path) as z:
        for k in z.files:
            part, field = k.split("/", 1)
            parts.setdefault(part, {})[field] = z[k]
    return {part: Trajectory.from_traces(tr) for part, tr in parts.items()}


def sweep_test_keys(test_seed: int) -> tuple:
    """The keys of a sweep's tests, (overtaking, density): split(PRNGKey(test_seed)).

    Every test unit drives from these: its E overtaking episodes from the first
    (`drive.trace_scenario`), its E episodes at every density from the second
    (`drive.trace_densities`); `rollouts` splits a key into its E episodes' keys. A script
    that replays the tests' episodes takes its keys from here (`Sweep.test_seed`)."""
    import jax

    k_over, k_dens = jax.random.split(jax.random.PRNGKey(test_seed))
    return k_over, k_dens


def _run_tests(
    out: Path, sw: Sweep, name: str, he_of, policy_of, params, pparams, progress: UnitProgress
) -> dict:
    """Overtaking and density traces plus the overtaking GIF of one driver:
    he_of(sim config, env params) -> HierarchicalEnv, policy_of(he) -> its Policy."""
    from optdrive.experiments import drive
    from optdrive.viz import render_rollout

    c = sw.train
    k_over, k_dens = sweep_test_keys(sw.test_seed)
    over = he_of(dataclasses.replace(c.sim, scenario="overtaking"), params)
    dens = he_of(drive.density_sim(c.sim, sw.test_densities), params)
    n, steps = sw.test_episodes, sw.overtaking_steps
    # the overtaking trace keeps its states: the GIF shows its first episode, the plotted one
    progress.phase("overtaking", n)
    opts = sw.test_compiler_options
    overtaking = drive.trace_scenario(
        over, policy_of(over), steps, n, k_over, pparams, True, compiler_options=opts
    )
    progress.phase("densities", n * len(sw.test_densities))
    traces = {
        "overtaking": overtaking,
        "density": drive.trace_densities(
            dens, policy_of(dens), sw.test_densities, sw.test_steps, n, k_dens, pparams, opts
        ),
    }
    _save_traces(out / TEST_DIR / f"{name}.npz", traces)
    progress.phase("gif")
    first = drive.first_episode(overtaking)
    gif = out / GIF_DIR / f"{name}.gif"
    gif.parent.mkdir(parents=True, exist_ok=True)
    render_rollout(over.env, first, gif, every=sw.gif_every, params=params)
    return {
        "traces": str((out / TEST_DIR / f"{name}.npz").relative_to(out)),
        "gif": str(gif.relative_to(out)),
    }


def _test_learned(out: Path, sw: Sweep, setup: str, progress: UnitProgress) -> dict:
    import numpy as np

    from optdrive.experiments import drive

    sel, run, local = selected_run(out, sw, setup)
    params = run.env_params()
    files = _run_tests(
        out,
        sw,
        setup,
        lambda sim, p: drive.scenario_env(sim, p, setup),
        lambda he: run.policy,
        params,
        run.seed_params(local),
        progress,
    )
    # the selected policy against its own random master, on the training traffic
    # (one program for both: a compilation of the env and options fewer)
    both = ("greedy", "random")
    progress.phase("random master", 2 * sw.test_episodes)
    m = run.only(local).evaluate(
        episodes=sw.test_episodes,
        policy=both,
        seed=sw.test_seed,
        compiler_options=sw.test_compiler_options,
    )
    scores = {p: float(np.mean(m["reward_mean"][:, i])) for i, p in enumerate(both)}
    return {
        "selected": sel,
        **files,
        "learned_score": scores["greedy"],
        "random_score": scores["random"],
    }


def _test_idm(out: Path, sw: Sweep, progress: UnitProgress) -> dict:
    from optdrive.experiments import drive
    from optdrive.rollout import IDMPolicy

    params = sw.train.env_params()  # the learned policies' training traffic
    return _run_tests(
        out,
        sw,
        IDM,
        lambda sim, p: drive.scenario_env(sim, p, "continuous"),
        lambda he: IDMPolicy(he.env),
        params,
        None,
        progress,
    )


def _test_shipped(out: Path, sw: Sweep, setup: str, progress: UnitProgress) -> dict:
    """The shipped policy of `setup` on this sweep's tests and traffic (as its own)."""
    from optdrive.experiments import drive
    from optdrive.train.pretrained import load_pretrained, meta

    run = load_pretrained(setup)
    files = _run_tests(
        out,
        sw,
        f"shipped-{setup}",
        lambda sim, p: drive.scenario_env(sim, p, setup),
        lambda he: run.policy,
        sw.train.env_params(),
        run.seed_params(0),
        progress,
    )
    return {"shipped": meta(setup), **files}
