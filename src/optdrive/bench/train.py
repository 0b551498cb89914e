"""`optdrive bench train`: seed-steps per second of the training program, after compilation.

A seed-step is one environment step plus one gradient step of one seed. The run uses the
real training program (`train.loop.Trainer.episode`): one warm-up episode of random
actions (no gradient steps; timed separately as `env_only_steps_per_s`), then
ceil(steps / T) timed episodes of T environment steps followed by T gradient steps, all
R seeds vmapped. By default the process is pinned to one core (`--cores 1`).

Speed ratios between setups are only as good as the host is steady. `--paired` measures
them side by side: each option setup runs at the same time as continuous, one process per
core, then again with the cores swapped, and its ratio is taken within each pair.
"""

from __future__ import annotations

import contextlib
import dataclasses
import json
import math
import os
import resource
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass
from typing import Literal

from optdrive.options.modes import CONTINUOUS, MODES, PAPER_MODES

SETUPS = tuple(m.name for m in PAPER_MODES)
"""What 'all' times: the paper's four (its slowdown claim is about them)."""
BASE = CONTINUOUS.name
"""The setup the others' speeds are quoted against (the paper's slowdowns)."""


@dataclass
class TrainBench:
    """Benchmark the training program of one setup (or all, side by side)."""

    setup: Literal[(*MODES, "all")] = "all"
    """Setup to time; 'all' times the four in `rounds` rounds (a fresh process each run)
    and adds each one's speed relative to continuous."""
    rounds: int = 2
    """With 'all': rounds over the four setups, alternately forward and backward
    (c o m h, h m o c, ...), so that a host that speeds up or slows down during the run
    favours no setup; each setup reports its best round (all of them in
    `rounds_seed_steps_per_s`)."""
    seeds: int = 10
    """Seeds R vmapped in the program."""
    steps: int = 20000
    """Timed environment steps (and as many gradient steps) per seed."""
    episode_steps: int = 5000
    """Episode length T (capped at --steps)."""
    buffer_size: int = 1_000_000
    """Replay capacity per seed (sets the memory footprint)."""
    vehicles: int = 50
    """Vehicle array size N."""
    fill: float = 0.0
    """Fraction of each replay buffer counted as filled before the timed episodes (with
    the zeros it was allocated with), so that the gradient steps sample from that much
    memory, as late in a long run (1.0: a full buffer, the steady state of the paper's
    300 episodes); 0: only what the bench's own episodes wrote."""
    cores: int = 1
    """CPU cores the process may use (pinned with sched_setaffinity); 0: leave as is."""
    paired: bool = False
    """With 'all': run each option setup `rounds` times at the same time as continuous,
    one process pinned to each of two cores, swapping the cores every round; its
    `vs_continuous` is the mean of the ratios measured within a pair (each in
    `paired_ratios`), which drift of the host cannot bias. Needs 2 cores."""
    json: bool = False
    """Print one JSON object instead of the table."""


def _pin(cores: int) -> list[int] | None:
    if cores <= 0 or not hasattr(os, "sched_setaffinity"):
        return None
    avail = sorted(os.sched_getaffinity(0))
    if cores > len(avail):
        raise ValueError(f"cores={cores}: only {len(avail)} available")
    os.sched_setaffinity(0, set(avail[:cores]))
    return avail[:cores]


def update_flops_per_row(learner, agent_cfg) -> float:
    """XLA's count of floating-point operations of one gradient step, per batch row,
    averaged over a period of the actor and target strides (their updates are delayed)."""
    import jax
    import jax.numpy as jnp

    B, period = agent_cfg.batch_size, math.lcm(agent_cfg.actor_stride, agent_cfg.target_stride)
    ex = learner.example_transition()
    batch = jax.tree_util.tree_map(lambda x: jnp.zeros((B, *x.shape), x.dtype), ex)

    def steps(ls, key):
        for step, k in enumerate(jax.random.split(key, period)):  # strides resolved at trace
            ls, _ = learner.update_from_noise(ls, batch, learner.update_noise(k, (), B), step)
        return ls

    ls = learner.init(jax.random.PRNGKey(0))
    cost = jax.jit(steps).lower(ls, jax.random.PRNGKey(1)).cost_analysis()
    return float(cost["flops"]) / (period * B)


def update_gflops(seed_steps: int, wall_s: float, env_only_per_s: float, rows: int, flops_row):
    """GFLOP/s of the gradient steps alone: the timed episodes' wall-clock less their
    environment steps at the warm-up episode's env-only rate, against XLA's flop count of
    `seed_steps` gradient steps of `rows` batch rows. None where the environment steps take
    all of the wall-clock (a noisy host): there is no update time left to divide by."""
    update_s = wall_s - seed_steps / env_only_per_s
    if update_s <= 0.0:
        return None
    return seed_steps * rows * flops_row / update_s / 1e9


def with_fill(ts, fill: float):
    """Training state whose replay buffers count the first `fill` of their slots as
    filled (writing continues after them): what the gradient steps' sampling touches."""
    import jax

    buf = ts.seeds.buffer  # stacked over seeds: leaves (R, capacity, ...)
    cap = jax.tree_util.tree_leaves(buf.data)[0].shape[1]
    n = round(fill * cap)
    size = buf.size.at[:].set(n)
    ptr = buf.ptr.at[:].set(n % cap)
    return ts.replace(seeds=ts.seeds.replace(buffer=buf.replace(size=size, ptr=ptr)))


def bench_setup(setup: str, cmd: TrainBench) -> dict:
    import jax

    from optdrive.sim.config import SimConfig
    from optdrive.train import TrainConfig, make_train

    T = min(cmd.episode_steps, cmd.steps)
    episodes = math.ceil(cmd.steps / T)
    cfg = TrainConfig(
        setup=setup,
        seeds=cmd.seeds,
        episodes=episodes + 1,
        episode_steps=T,
        warmup_steps=T,
        buffer_size=cmd.buffer_size,
        sim=SimConfig(n_vehicles=cmd.vehicles),
    )
    trainer = make_train(cfg)
    ts = with_fill(trainer.init(jax.random.PRNGKey(0)), cmd.fill)
    t0 = time.perf_counter()
    episode = trainer.episode.lower(ts).compile()
    compile_s = time.perf_counter() - t0

    t0 = time.perf_counter()
    ts, m = episode(ts)  # warm-up: random actions, no gradient steps
    jax.block_until_ready(m)
    env_only = cmd.seeds * T / (time.perf_counter() - t0)

    t0 = time.perf_counter()
    for _ in range(episodes):
        ts, m = episode(ts)
    jax.block_until_ready(m)
    wall = time.perf_counter() - t0
    assert int(ts.grad_steps) == episodes * T, "the timed episodes must all take gradient steps"
    seed_steps = cmd.seeds * episodes * T
    flops_row = update_flops_per_row(trainer.learner, cfg.agent)
    return {
        "setup": setup,
        "seeds": cmd.seeds,
        "timed_steps_per_seed": episodes * T,
        "seed_steps_per_s": seed_steps / wall,
        "env_only_steps_per_s": env_only,
        "compile_s": compile_s,
        "wall_s": wall,
        "peak_rss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024,
        "collisions": int(m["collisions"].sum()),
        "buffer_fill": int(ts.seeds.buffer.size[0]),
        "update_flops_per_row": flops_row,
        "update_gflops_per_s": update_gflops(
            seed_steps, wall, env_only, cfg.agent.batch_size, flops_row
        ),
    }


def _argv(setup: str, cmd: TrainBench, cores: int) -> list[str]:
    argv = [sys.executable, "-m", "optdrive.cli", "bench", "train", "--setup", setup, "--json"]
    for f in dataclasses.fields(cmd):
        if f.name not in ("setup", "json", "paired", "cores"):
            argv += [f"--{f.name.replace('_', '-')}", str(getattr(cmd, f.name))]
    return argv + ["--cores", str(cores)]


def _result(setup: str, returncode: int, stdout: str, stderr: str) -> dict:
    if returncode != 0:
        raise RuntimeError(f"bench train --setup {setup} failed:\n{stderr[-2000:]}")
    return json.loads(stdout.strip().splitlines()[-1])["results"][0]


def _in_subprocess(setup: str, cmd: TrainBench) -> dict:
    """One setup in a fresh process: its own peak memory, no allocator history."""
    res = subprocess.run(_argv(setup, cmd, cmd.cores), capture_output=True, text=True)
    return _result(setup, res.returncode, res.stdout, res.stderr)


def _read(f) -> str:
    f.seek(0)
    return f.read()


def _pair_in_subprocesses(setups: tuple[str, str], cores: tuple[int, int], cmd) -> list[dict]:
    """Two setups at the same time, each in a fresh process pinned to its own core."""
    with contextlib.ExitStack() as stack:
        # output to files, not pipes: a child must never stall on a full pipe that the
        # parent reads only after the other child has ended
        files = [[stack.enter_context(tempfile.TemporaryFile("w+")) for _ in "oe"] for _ in setups]
        procs = []
        # an interrupted bench leaves no child running on
        stack.callback(lambda: [p.kill() for p in procs if p.poll() is None])
        for s, c, (out, err) in zip(setups, cores, files, strict=True):
            procs.append(subprocess.Popen(_argv(s, cmd, 0), stdout=out, stderr=err, text=True))
            # pinned from here (the child, with --cores 0, keeps it); it is still starting
            # Python then, long before JAX starts a thread or the timing begins
            os.sched_setaffinity(procs[-1].pid, {c})
        codes = [p.wait() for p in procs]
        texts = [[_read(f) for f in pair] for pair in files]
    return [
        _result(s, code, *t) | {"cores": [c]}
        for s, c, code, t in zip(setups, cores, codes, texts, strict=True)
    ]


def pair_order(cores: list[int], rounds: int) -> list[tuple[tuple[str, str], tuple[int, int]]]:
    """(setups, cores) of the paired runs: each option setup `rounds` times beside
    continuous, on the two cores one way, then the other, alternately."""
    a, b = cores
    swaps = [(a, b) if r % 2 == 0 else (b, a) for r in range(rounds)]
    return [((BASE, s), cc) for s in SETUPS if s != BASE for cc in swaps]


def paired_rows(pairs: list[list[dict]]) -> list[dict]:
    """Per setup (in SETUPS order) its fastest run, every run's speed, the largest peak
    memory and, for the option setups, the ratio to continuous within each pair
    (`paired_ratios`) and their mean (`vs_continuous`)."""
    rows = best_rounds([r for pair in pairs for r in pair])
    ratios = {s: [] for s in SETUPS}
    for cont, other in pairs:
        ratios[other["setup"]].append(other["seed_steps_per_s"] / cont["seed_steps_per_s"])
    for r in rows:
        got = ratios[r["setup"]] if r["setup"] != BASE else [1.0]
        r["paired_ratios"] = got
        r["vs_continuous"] = sum(got) / len(got)
    return rows


def round_order(rounds: int) -> list[str]:
    """The setups of `rounds` rounds, alternately forward and backward."""
    return [s for r in range(rounds) for s in (SETUPS if r % 2 == 0 else SETUPS[::-1])]


def best_rounds(runs: list[dict]) -> list[dict]:
    """Per setup (in SETUPS order), its fastest run, with every run's speed and the
    largest peak memory of its runs."""
    rows = []
    for s in SETUPS:
        mine = [r for r in runs if r["setup"] == s]
        best = max(mine, key=lambda r: r["seed_steps_per_s"])
        rows.append(
            best
            | {
                "rounds_seed_steps_per_s": [r["seed_steps_per_s"] for r in mine],
                "peak_rss_mb": max(r["peak_rss_mb"] for r in mine),
            }
        )
    return rows


def run_train_bench(cmd: TrainBench) -> dict:
    for name in ("seeds", "steps", "episode_steps", "buffer_size", "rounds"):
        if getattr(cmd, name) < 1:
            raise ValueError(f"{name}={getattr(cmd, name)}: must be >= 1")
    if not 0.0 <= cmd.fill <= 1.0:
        raise ValueError(f"fill={cmd.fill}: must be in [0, 1]")
    if cmd.paired and cmd.setup != "all":
        raise ValueError(f"paired with setup={cmd.setup!r}: pairs need setup='all'")
    if cmd.paired:  # each option setup beside continuous, one process per core, swapped
        cores = sorted(os.sched_getaffinity(0))[:2]
        if len(cores) < 2:
            raise ValueError(f"paired: needs 2 cores, this process may use {len(cores)}")
        pairs = [_pair_in_subprocesses(s, cc, cmd) for s, cc in pair_order(cores, cmd.rounds)]
        rows, pinned = paired_rows(pairs), cores
    elif cmd.setup == "all":  # each in its own process, in alternating rounds
        rows = best_rounds([_in_subprocess(s, cmd) for s in round_order(cmd.rounds)])
        pinned = rows[0].get("cores")
    else:
        pinned = _pin(cmd.cores)
        rows = [bench_setup(cmd.setup, cmd) | {"cores": pinned}]
    import jax

    if not cmd.paired:
        base = next((r["seed_steps_per_s"] for r in rows if r["setup"] == BASE), None)
        for r in rows:
            r["vs_continuous"] = r["seed_steps_per_s"] / base if base else None
    # the speed ratio if time went as the gradient step's arithmetic: what to expect of
    # vs_continuous where the dots dominate
    flops = next((r["update_flops_per_row"] for r in rows if r["setup"] == BASE), None)
    for r in rows:
        r["flops_vs_continuous"] = flops / r["update_flops_per_row"] if flops else None
    out = {
        "bench": "train",
        "cores": pinned,
        "backend": jax.default_backend(),
        "xla_flags": os.environ.get("XLA_FLAGS", ""),  # optdrive.runtime.xla tuning included
        "buffer_size": cmd.buffer_size,
        "mode": "paired" if cmd.paired else ("rounds" if cmd.setup == "all" else "single"),
        "results": rows,
        **(dict(rows[0]) if len(rows) == 1 else {}),
    }
    if cmd.json:
        print(json.dumps(out))
    else:
        rounds = f", best of {cmd.rounds} rounds" if cmd.setup == "all" else ""
        if cmd.paired:
            rounds = ", beside continuous on the other core (ratio: mean within pairs)"
        print(f"bench train: {cmd.seeds} seeds, buffer {cmd.buffer_size}, cores {pinned}{rounds}")
        hdr = f"{'setup':<11}{'seed-steps/s':>14}{'vs cont.':>10}{'flop/row':>10}{'flop ratio':>12}"
        print(hdr + f"{'update GFLOP/s':>16}{'env-only/s':>12}{'compile s':>11}{'peak RSS MB':>13}")

        def ratio(x):
            return f"{x:.3f}" if x else "-"

        def gflops(x):
            return f"{x:.1f}" if x else "-"

        for r in rows:
            print(
                f"{r['setup']:<11}{r['seed_steps_per_s']:>14,.0f}{ratio(r['vs_continuous']):>10}"
                f"{r['update_flops_per_row']:>10,.0f}{ratio(r['flops_vs_continuous']):>12}"
                f"{gflops(r.get('update_gflops_per_s')):>16}"
                f"{r['env_only_steps_per_s']:>12,.0f}{r['compile_s']:>11.1f}"
                f"{r['peak_rss_mb']:>13,.0f}"
            )
    return out
