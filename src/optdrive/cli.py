"""Command line: `optdrive reproduce | report | test-seeds | train | evaluate | render | score
| bench ...` (sim, safety, train, checkpoint).

Each command is a typed dataclass whose field docstrings are the help text (tyro).
Heavy imports happen inside the commands so `--help` stays fast.
"""

from __future__ import annotations

import json
import os
import shlex
import sys
from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal

import tyro
import tyro.conf

from optdrive import runtime
from optdrive.experiments.config import Overrides
from optdrive.runtime.process import Interrupt
from optdrive.train.config import TrainConfig


@dataclass
class Render:
    """Roll out a driver on the simulator, write a GIF or MP4, print the episode metrics."""

    policy: str = "idm"
    """Ego driver: 'idm' (the IDM/MOBIL reference), 'random', 'sweep' (full lateral authority,
    edge to edge: a safety worst case) or 'zero' (keep speed and lane)."""
    mode: str = "continuous"
    """Action interface: 'continuous', or options / combined / hybrid with --policy random
    (a random master over the open options; the frames show the active options)."""
    steps: int = 600
    """MDP steps to simulate (0.1 s each)."""
    out: Path = Path("ride.gif")
    """Output video: .gif, or .mp4 (needs the 'video' extra)."""
    scenario: str = "random"
    """Initial state: 'random', 'overtaking' or 'cut_in'."""
    road: str = "circuit"
    """Road preset: 'circuit', 'hwsim' or 'straight'."""
    vehicles: int = 50
    """Array size N (ego included); random traffic uses a density drawn from EnvParams."""
    seed: int = 0
    """PRNG seed of the initial state (and of random actions)."""
    every: int = 1
    """Render every k-th step."""
    json: bool = False
    """Print the metrics as one JSON object."""
    run: Path | None = None
    """Render the trained policy of this run directory (then --policy and --mode are
    ignored; road and vehicle count come from the run)."""
    pretrained: str | None = None
    """Render the trained policy of this setup shipped with the package (instead of
    --run; `optdrive.load_pretrained`)."""
    which: str | None = None
    """With --run: 'best' (the paper's selection rule; the default), 'final' (seed 0 of the
    final parameters) or an evaluated episode number (seed 0)."""


def _trained(run_dir: Path | None, pretrained: str | None, which: str | None, default: str):
    """(TrainedRun, its name, which) of --run DIR (with --which, `default` if not given) or
    --pretrained SETUP (one of them)."""
    if (run_dir is None) == (pretrained is None):
        raise ValueError("run / pretrained: give exactly one of a run directory and --pretrained")
    if pretrained is not None:
        from optdrive.train.pretrained import load_pretrained

        if which is not None:  # else silently ignored: a shipped policy is one policy
            raise ValueError(
                f"which={which!r}: a shipped policy is one, its sweep's selected seed and "
                "evaluation (which='best'); --which is for a run directory"
            )
        return load_pretrained(pretrained), f"pretrained {pretrained}", "best"
    from optdrive.train.trained import TrainedRun

    which = default if which is None else which
    return TrainedRun.load(run_dir, which), f"{run_dir} ({which})", which


def render(cmd: Render) -> dict:
    import jax
    import numpy as np

    from optdrive.options.hierarchy import HierarchicalEnv
    from optdrive.rollout import fixed_policy, rollout
    from optdrive.rollout.metrics import episode_metrics
    from optdrive.sim import SimConfig
    from optdrive.sim.env import Env
    from optdrive.viz import render_rollout
    from optdrive.viz.video import check_video_path

    if cmd.steps < 1:
        raise ValueError(f"steps={cmd.steps}: must be >= 1")
    try:  # before the rollout, which takes a while
        check_video_path(cmd.out)
    except (ValueError, ImportError) as e:
        raise ValueError(f"out: {e}") from None
    if cmd.run is not None or cmd.pretrained is not None:
        run, name, _ = _trained(cmd.run, cmd.pretrained, cmd.which, "best")
        he, policy, pparams = run.env(cmd.scenario), run.policy, run.seed_params(0)
    else:
        sim = SimConfig(n_vehicles=cmd.vehicles, road=cmd.road, scenario=cmd.scenario)
        env = Env(sim)
        he, policy, pparams = (
            HierarchicalEnv(env, cmd.mode),
            fixed_policy(cmd.policy, env, cmd.mode),
            None,
        )
        name = cmd.policy
    env = he.env

    def run_one(key, pparams):
        return rollout(he, policy, key, cmd.steps, policy_params=pparams, keep_states=True)

    traj = jax.jit(run_one)(jax.random.PRNGKey(cmd.seed), pparams)
    path = render_rollout(env, traj, cmd.out, every=cmd.every)
    m = episode_metrics(traj, env.road, env.config.dt, env.config.d_max)
    metrics = {
        "policy": name,
        "video": str(path),
        **{k: np.asarray(v).item() for k, v in m.items()},
    }
    if cmd.json:
        print(json.dumps(metrics))
    else:
        print(f"wrote {path}")
        for k, v in metrics.items():
            print(f"  {k:24s} {v:.4g}" if isinstance(v, float) else f"  {k:24s} {v}")
    return metrics


@dataclass
class Train:
    """Train one setup (R seeds vmapped) into a run directory; --resume continues it."""

    out: Path = Path("runs/default")
    """Run directory (created; an existing run needs --resume)."""
    resume: bool = False
    """Continue the run in --out from its last checkpoint (its config is the default; a
    flag that changes anything but --episodes is an error)."""
    progress: bool = True
    """Show a progress bar."""
    config: TrainConfig = field(default_factory=TrainConfig)
    """The training configuration."""


def _out_arg(argv: list[str]) -> Path | None:
    for i, a in enumerate(argv):
        if a == "--out" and i + 1 < len(argv):
            return Path(argv[i + 1])
        if a.startswith("--out="):
            return Path(a.split("=", 1)[1])
    return None


def train(argv: list[str]) -> dict:
    from optdrive.train.run import finished_summary, load_run_config, train_run

    default = Train()
    if "--resume" in argv:
        out = _out_arg(argv) or default.out
        default = Train(out=out, resume=True, config=load_run_config(out))
    cmd = tyro.cli(
        tyro.conf.OmitArgPrefixes[Train], args=argv, default=default, prog="optdrive train"
    )
    done = cmd.resume and finished_summary(cmd.out, cmd.config) is not None
    # a finished run returns its summary at once (not compiled, no evaluation redone)
    summary = train_run(cmd.config, cmd.out, resume=cmd.resume, progress=cmd.progress)
    if done:
        n = cmd.config.episodes
        print(
            f"optdrive train: {cmd.out} has finished its {n} episodes; nothing to resume "
            f"(--episodes N, above {n}, trains on)",
            file=sys.stderr,
        )
    print(json.dumps(summary))
    return summary


@dataclass
class Evaluate:
    """Evaluate a trained run on a scenario at a fixed traffic density."""

    run: tyro.conf.Positional[Path | None] = None
    """Run directory (or --pretrained)."""
    pretrained: str | None = None
    """Evaluate the trained policy of this setup shipped with the package instead of a
    run directory (`optdrive.load_pretrained`)."""
    scenario: str = "random"
    """'random' traffic, 'overtaking' (one slower vehicle ahead) or 'cut_in'."""
    density: float | None = None
    """Traffic density (vehicles / km / lane); default: the training range."""
    which: str | None = None
    """With a run directory: 'final' (every seed's final parameters; the default), 'best'
    (the selected policy) or an evaluated episode number."""
    policy: str = "greedy"
    """'greedy' (the learned master) or 'random' (uniform over the open choices)."""
    episodes: int = 10
    """Episodes E per seed."""
    steps: int = 0
    """Steps per episode; 0: the run's evaluation length."""
    seed: int = 0
    """PRNG seed of the episodes (the same episodes for every seed of the run)."""
    json: bool = False
    """Print one JSON object."""


def evaluate(cmd: Evaluate) -> dict:
    import numpy as np

    if cmd.episodes < 1 or cmd.steps < 0:
        bad = "episodes" if cmd.episodes < 1 else "steps"
        raise ValueError(f"{bad}={getattr(cmd, bad)}: must be >= {1 if bad == 'episodes' else 0}")
    run, name, which = _trained(cmd.run, cmd.pretrained, cmd.which, "final")
    cfg, seeds = run.config, run.seeds
    m = run.evaluate(
        cmd.scenario, cmd.density, cmd.episodes, cmd.steps or None, cmd.policy, cmd.seed
    )
    per_seed = {k: np.asarray(v, np.float64).mean(axis=1).tolist() for k, v in m.items()}
    per_seed["collisions"] = np.asarray(m["collisions"]).sum(axis=1).tolist()
    out = {
        "run": name,
        "setup": cfg.setup,
        "which": which,
        "policy": cmd.policy,
        "scenario": cmd.scenario,
        "density": cmd.density,
        "seeds": seeds,
        "per_seed": per_seed,
        "mean": {k: float(np.mean(v)) for k, v in per_seed.items()},
    }
    if cmd.json:
        print(json.dumps(out))
    else:
        keys = ["return", "reward_mean", "speed_mean", "right_lane_share", "collisions"]
        print(f"{cfg.setup} ({name}, {cmd.policy}) on {cmd.scenario}, density {cmd.density}")
        print(f"{'seed':>5}" + "".join(f"{k:>18}" for k in keys))
        for i, s in enumerate(seeds):
            print(f"{s:>5}" + "".join(f"{per_seed[k][i]:>18.4g}" for k in keys))
        print(f"{'mean':>5}" + "".join(f"{out['mean'][k]:>18.4g}" for k in keys))
    return out


BENCHES = {
    "sim": "simulator throughput: env-steps/s after compilation (or through Gymnasium)",
    "safety": "random masters and IDM/MOBIL across roads, traffic and densities: collisions",
    "train": "seed-steps/s of the training program of each setup, after compilation",
    "checkpoint": "time and size of a training checkpoint, whole against incremental",
}


@dataclass
class Score:
    """Score a driver on the benchmark's task suite beside the reference drivers (IDM/MOBIL
    and the four shipped policies): mean reward per step with 95 % intervals, collisions,
    the safety layer's interventions, lane changes, jerk, speed, right-lane share, centre
    offset, per task and overall (optdrive.benchmark). Give one driver: --pretrained,
    --run, --fixed, --callable or --sb3; or --write-reference."""

    pretrained: str | None = None
    """A policy shipped with the package: continuous, options, combined or hybrid."""
    run: Path | None = None
    """A trained run directory (its policy chosen by --which)."""
    which: str = "best"
    """With --run: 'best' (the paper's selection rule), 'final' or an evaluated episode."""
    fixed: str | None = None
    """A fixed policy: 'idm' (the IDM/MOBIL reference ego)."""
    callable: str | None = None
    """A batched NumPy callable 'module:name' (with --mode): fn(obs) or fn(obs, mask) ->
    actions (optdrive.benchmark.agents)."""
    sb3: Path | None = None
    """A Stable-Baselines3 model file (with --algo; needs the 'sb3' extra)."""
    algo: str | None = None
    """The SB3 algorithm: PPO, A2C, DQN, DDPG, TD3, SAC or MaskablePPO."""
    mode: str | None = None
    """The mode the driver drives (required with --callable; checked otherwise)."""
    suite: str = "full"
    """The suite: 'full' (the paper's tests and traffic mixes) or 'smoke' (CI)."""
    tasks: tuple[str, ...] = ()
    """Score only these tasks of the suite."""
    no_safety: bool = False
    """Drive with the safety layer off (EnvParams.safety_layer = 0): the raw collision rate."""
    json: bool = False
    """Print one JSON object (suite version, per-task figures, overall, reference rows)."""
    figure: Path | None = None
    """Write a scorecard figure here (e.g. score.png)."""
    write_reference: bool = False
    """Score the reference drivers on --suite and write the package's scorecard
    (optdrive/benchmark/reference/<suite>.json, or --reference-out)."""
    reference_out: Path | None = None
    """With --write-reference: write the scorecard here instead."""
    compile_cache: str | None = None
    """Folder of JAX's persistent compilation cache (a second score compiles nothing;
    unset or 'none', as for the other commands: no cache)."""


def _score_agent(cmd: Score):
    from optdrive.benchmark import agents

    given = {
        "--pretrained": cmd.pretrained,
        "--run": cmd.run,
        "--fixed": cmd.fixed,
        "--callable": cmd.callable,
        "--sb3": cmd.sb3,
    }
    chosen = [k for k, v in given.items() if v is not None]
    if len(chosen) != 1:
        raise ValueError(f"agent: give exactly one of {', '.join(given)} (got {chosen or 'none'})")
    if cmd.sb3 is not None:
        if cmd.algo is None:
            raise ValueError(f"--algo: required with --sb3 (one of {agents.SB3_ALGOS})")
        return agents.from_sb3(cmd.sb3, cmd.algo, cmd.mode)
    if cmd.algo is not None:
        raise ValueError("--algo: only with --sb3")
    if cmd.callable is not None:
        if cmd.mode is None:
            raise ValueError("--mode: required with --callable")
        return agents.from_callable(agents.load_callable(cmd.callable), cmd.mode, cmd.callable)
    if cmd.pretrained is not None:
        return agents.resolve(agents.pretrained(cmd.pretrained), cmd.mode)
    if cmd.fixed is not None:
        return agents.resolve(agents.fixed(cmd.fixed), cmd.mode)
    return agents.resolve(agents.from_run(cmd.run, cmd.which), cmd.mode)


def score(cmd: Score) -> dict:
    from optdrive import benchmark
    from optdrive.benchmark.suite import get_suite, select

    select(get_suite(cmd.suite), cmd.tasks)  # unknown suite or task: before any work
    if cmd.compile_cache and cmd.compile_cache != "none":
        runtime.use_compile_cache(cmd.compile_cache)

    def progress(msg):
        print(f"optdrive score: {msg}", file=sys.stderr, flush=True)

    if cmd.write_reference:
        if cmd.tasks or cmd.no_safety:
            raise ValueError("--write-reference: scores the whole suite with the safety layer")
        data = benchmark.write_reference(cmd.suite, cmd.reference_out, progress=progress)
        for d, r in data["drivers"].items():
            o = r["overall"]
            print(f"{d:12s} reward {o['reward_mean']:.4f}  collisions {o['collisions']}  "
                  f"interventions {o['intervention_rate']:.3f}  ({r['wall_s']:.0f} s)")  # fmt: skip
        return data
    agent = _score_agent(cmd)
    result = benchmark.score(
        agent, cmd.suite, safety=not cmd.no_safety, tasks=cmd.tasks, progress=progress
    )
    if cmd.figure is not None:
        benchmark.figure(result, cmd.figure)
    if cmd.json:
        print(json.dumps(result, allow_nan=False))
    else:
        print(benchmark.table(result))
        if cmd.figure is not None:
            print(f"wrote {cmd.figure}")
    return result


@dataclass
class Reproduce:
    """The paper's protocol in one command: train the four setups, select each one's best
    seed, test them and the IDM/MOBIL ego on the overtaking benchmark and across traffic
    densities, and write report.md / report.html / results.json / figures / GIFs to --out.
    An interrupted sweep resumes where it stopped when run again with the same flags."""

    budget: Literal["quick", "paper", "tiny"] = "quick"
    """quick: 3 seeds x 30 episodes of 1000 steps on light traffic (minutes on a laptop);
    paper: 10 seeds x 300 episodes of 5000 steps, the paper's hyperparameters; tiny: a
    smoke test of the pipeline (about 6 minutes on 2 cores, compilation included; it
    learns nothing)."""
    out: Path = Path("runs/reproduce")
    """Output folder (created; holding a sweep, it is resumed)."""
    executor: Literal["local", "ray", "inline"] = "local"
    """local: one worker process per core; ray: tasks on a Ray cluster (the 'ray' extra;
    --out on a file system every node shares); inline: in this process, one at a time."""
    address: str | None = None
    """Ray cluster address (e.g. 'auto' or 'ray://host:10001'); default: a local instance."""
    workers: int = 0
    """Worker processes (local) or CPUs of the local Ray instance; 0: all cores."""
    change: Overrides = field(default_factory=Overrides)
    """Budget fields to change (flags without a prefix: --seeds, --episodes, ...)."""
    compile_cache: str = ""
    """Folder of JAX's persistent compilation cache shared by the units ('': OUT/.jax_cache;
    'none': no cache)."""
    json: bool = False
    """Print the claims table as one JSON object at the end."""
    progress: bool = True
    """Show the running units' progress (live on a terminal, plain lines otherwise)."""
    allow_code_change: bool = False
    """Resume although finished units ran on other code of sim/options/agents/rollout/
    train than this source (refused by default: their results would not match)."""


@dataclass
class Report:
    """Redraw a finished reproduction's claims, figures, report.md and report.html from its
    results.json alone (an archive without the test traces, after a change to the claims
    or the report); nothing is measured again."""

    out: tyro.conf.Positional[Path]
    """The reproduction's folder (holding results.json)."""


def report(cmd: Report) -> dict:
    from optdrive.experiments.report import redraw

    data = redraw(cmd.out)
    print(f"redrew {cmd.out / 'report.md'} and {cmd.out / 'report.html'}")
    for c in data["claims"]:
        print(f"  [{c['verdict']}] {c['claim']}")
    return data


@dataclass
class Beyond:
    """Judge a finished, seed-tested reproduction of a setup beyond the paper's four (for
    example `reproduce --setups cruise`) beside the paper's reproduction, on the same test
    episodes: write OUT/results.json's "best_setup" and "beyond" (each criterion of issue
    41 with its value and verdict) and OUT/beyond.md (experiments.beyond)."""

    out: tyro.conf.Positional[Path]
    """The new setup's reproduction (holding results.json with every seed tested)."""
    paper: Path = Path("docs/results/paper")
    """The paper's reproduction to judge beside."""


def beyond(cmd: Beyond) -> dict:
    from optdrive.experiments.beyond import judge

    res = judge(cmd.out, cmd.paper)
    print(f"wrote {cmd.out / 'results.json'} and {cmd.out / 'beyond.md'}: best {res['best_setup']}")
    for s, j in res["beyond"]["setups"].items():
        for k, v in j.items():
            print(f"  {s} [{v['verdict']}] {k}")
    return res


@dataclass
class Seeds:
    """Test every seed's policy of each setup of a finished or archived reproduction on the
    selected policies' test episodes; writes OUT/seeds/<setup>.json (resumable per setup),
    from which `optdrive report OUT` adds intervals over the seeds to every claim."""

    out: tyro.conf.Positional[Path]
    """The reproduction's folder (holding sweep.json and train/)."""
    workers: int = 0
    """Worker processes, one policy each (0: one per core)."""
    which: Literal["selected", "final"] = "selected"
    """selected: each seed's own pick by the selection rule (its best evaluation after 2/3
    of training), or where the folder lacks it the best of its evaluations after 2/3 whose
    parameters it keeps (recorded per seed); final: every seed's final parameters."""
    compile_cache: str = "none"
    """Folder of JAX's persistent compilation cache for the workers ('none': none)."""


def seeds(cmd: Seeds) -> dict:
    from optdrive.experiments import seeds

    return seeds.main(cmd.out, cmd.workers, cmd.which, cmd.compile_cache)


@dataclass
class Ablate:
    """Run the whole protocol under each variant of a named ablation (experiments.ablation:
    'choices' sets the paper-silent traffic mix and keep-right penalty to their plain
    defaults beside today's; 'levers' trains flex and denser traffic, beyond the paper),
    test every seed of each, and write OUT/results.json and OUT/report.md with the
    variants' claims side by side. Resumable, as `reproduce`."""

    ablation: tyro.conf.Positional[Literal["choices", "levers"]]
    """The ablation (experiments.ablation.ABLATIONS)."""
    only: tuple[str, ...] = ()
    """Run only these variants (default: all); the tables then list the variants not yet
    run as missing."""
    out: Path = Path("runs/ablation")
    """Output folder; each variant in OUT/<variant>."""
    budget: Literal["quick", "paper", "tiny"] = "paper"
    """The budget every variant starts from (see `optdrive reproduce --help`)."""
    workers: int = 0
    """Worker processes; 0: all cores."""
    change: Overrides = field(default_factory=Overrides)
    """Budget fields to change for every variant (flags without a prefix, as `reproduce`);
    a field the variant sets is refused."""
    compile_cache: str = ""
    """Folder of JAX's persistent compilation cache ('': each variant's OUT/<variant>/.jax_cache;
    'none': no cache)."""
    allow_code_change: bool = False
    """As `reproduce --allow-code-change`."""


def ablate(cmd: Ablate) -> dict:
    from optdrive.experiments import ablation

    result = ablation.run(
        cmd.ablation, cmd.out, cmd.budget, cmd.change, cmd.workers, cmd.compile_cache,
        print, cmd.allow_code_change, cmd.only,
    )  # fmt: skip
    print(f"wrote {cmd.out / 'results.json'} and {cmd.out / 'report.md'}")
    return result


class _Echo:
    """print() to one stream, which the progress view draws on too."""

    def __init__(self, stream):
        self.stream = stream

    def __call__(self, *a):
        print(*a, file=self.stream, flush=True)


def reproduce(cmd: Reproduce) -> dict:
    from optdrive.experiments import budget_sweep
    from optdrive.experiments.sweep import reproduce as run

    sweep = cmd.change.apply(budget_sweep(cmd.budget))
    echo = _Echo(sys.stderr if cmd.json else sys.stdout)
    cache = None if cmd.compile_cache == "none" else cmd.compile_cache
    data = run(
        sweep, cmd.out, cmd.executor, cmd.address, cmd.workers, echo, cache, cmd.progress,
        cmd.allow_code_change,
    )  # fmt: skip
    if cmd.json:
        print(json.dumps({"out": str(cmd.out), "claims": data["claims"]}))
    else:
        print(f"wrote {cmd.out / 'report.md'} and {cmd.out / 'report.html'}")
        for c in data["claims"]:
            print(f"  [{c['verdict']}] {c['claim']}: {c['measured']}")
    return data


def _bench(argv: list[str]) -> None:
    from optdrive.bench.checkpoint import CheckpointBench, run_checkpoint_bench
    from optdrive.bench.safety import SafetyBench, run_safety_bench
    from optdrive.bench.sim import SimBench, run_sim_bench
    from optdrive.bench.train import TrainBench, run_train_bench

    benches = {
        "sim": (SimBench, run_sim_bench),
        "safety": (SafetyBench, run_safety_bench),
        "train": (TrainBench, run_train_bench),
        "checkpoint": (CheckpointBench, run_checkpoint_bench),
    }
    if not argv or argv[0] in ("-h", "--help"):
        print(_listing("optdrive bench", BENCHES), file=sys.stdout if argv else sys.stderr)
        raise SystemExit(0 if argv else 2)
    if argv[0] not in benches:
        print(f"optdrive bench: unknown bench {argv[0]!r}; choose from {list(BENCHES)}",
              file=sys.stderr)  # fmt: skip
        raise SystemExit(2)
    cls, run = benches[argv[0]]
    run(tyro.cli(cls, args=argv[1:], prog=f"optdrive bench {argv[0]}"))


def _host_devices(cmd: str, rest: list[str]) -> int | None:
    """One XLA host device per CPU core for `bench sim` alone, which splits its batch over
    them: the training program runs ~15 % slower on one pinned core when the host has
    several devices (measured side by side on the two cores). Not for `bench sim --gym`:
    one env stepped from Python runs slower beside a second host device (1,988-2,822 vs
    3,589-4,696 steps/s, measured alternately)."""
    sim = cmd == "bench" and rest[:1] == ["sim"] and "--gym" not in rest
    return (os.cpu_count() or 1) if sim else None


def _interrupted(cmd: str, rest: list[str]) -> str:
    """The one line a Ctrl-C prints: what is kept and the command that resumes."""
    if cmd == "reproduce":
        again = shlex.join(["optdrive", "reproduce", *rest])
        kept = "finished units and checkpoints are kept"
        return f"optdrive reproduce: interrupted; {kept}; resume with: {again}"
    if cmd == "train":
        out = _out_arg(rest) or Train().out
        again = shlex.join(["optdrive", "train", "--out", str(out), "--resume"])
        return f"optdrive train: interrupted; the last checkpoint is kept; resume with: {again}"
    if cmd in ("test-seeds", "ablate"):
        again = shlex.join(["optdrive", cmd, *rest])
        return f"optdrive {cmd}: interrupted; what finished is kept; resume with: {again}"
    return f"optdrive {cmd}: interrupted"


COMMANDS = {
    "reproduce": "the paper's protocol: train the four setups, test them, write the report",
    "report": "redraw a finished reproduction's claims and report from its results.json",
    "test-seeds": "test every seed of a finished reproduction on its test episodes",
    "ablate": "the whole protocol under each variant of a named ablation",
    "beyond": "judge a reproduction of a setup beyond the paper's beside the paper's",
    "train": "train one setup (R seeds) into a run directory; --resume continues it",
    "evaluate": "evaluate a trained run or a shipped policy on a scenario",
    "render": "roll out a driver and write a GIF or MP4 of it",
    "score": "score a driver on the benchmark's task suite beside the reference drivers",
    "bench": "benchmarks: " + ", ".join(BENCHES) + " (optdrive bench --help)",
    "archive": "copy a sweep folder without what only training needs",
    "export-pretrained": "write a finished reproduction's selected policies to a folder",
}


def _listing(prog: str, entries: dict[str, str]) -> str:
    """Usage, then a line per command (or bench) with what it does."""
    width = max(map(len, entries))
    lines = [f"usage: {prog} {{{','.join(entries)}}} [options]   ({prog} NAME --help)", ""]
    return "\n".join(lines + [f"  {name:<{width}}  {what}" for name, what in entries.items()])


def main(argv: list[str] | None = None) -> None:
    program = argv is None  # the `optdrive` program itself, not a caller in Python
    argv = sys.argv[1:] if argv is None else list(argv)
    if not argv or argv[0] in ("-h", "--help"):
        print(_listing("optdrive", COMMANDS), file=sys.stdout if argv else sys.stderr)
        raise SystemExit(0 if argv else 2)
    cmd, rest = argv[0], argv[1:]
    with Interrupt(_interrupted(cmd, rest)) as interrupt:
        try:
            runtime.configure(host_devices=_host_devices(cmd, rest))
            _run(cmd, rest)
        except ValueError as e:  # bad input: one clear line, no traceback
            print(f"optdrive {cmd}: error: {e}", file=sys.stderr)
            raise SystemExit(2) from None
        except KeyboardInterrupt:  # Ctrl-C: one line, no traceback (workers are stopped)
            # hard where XLA may still be computing here (not in a sweep's parent, whose
            # worker pool would then leave its semaphores to the resource tracker's warning)
            interrupt.exit(hard=program and runtime.backend_started())


def _run(cmd: str, rest: list[str]) -> None:
    if cmd == "bench":
        _bench(rest)
    elif cmd == "render":
        render(tyro.cli(Render, args=rest, prog="optdrive render"))
    elif cmd == "train":
        train(rest)
    elif cmd == "reproduce":
        reproduce(
            tyro.cli(tyro.conf.OmitArgPrefixes[Reproduce], args=rest, prog="optdrive reproduce")
        )
    elif cmd == "report":
        report(tyro.cli(Report, args=rest, prog="optdrive report"))
    elif cmd == "test-seeds":
        seeds(tyro.cli(Seeds, args=rest, prog="optdrive test-seeds"))
    elif cmd == "ablate":
        ablate(tyro.cli(tyro.conf.OmitArgPrefixes[Ablate], args=rest, prog="optdrive ablate"))
    elif cmd == "beyond":
        beyond(tyro.cli(Beyond, args=rest, prog="optdrive beyond"))
    elif cmd == "evaluate":
        evaluate(tyro.cli(Evaluate, args=rest, prog="optdrive evaluate"))
    elif cmd == "score":
        score(tyro.cli(Score, args=rest, prog="optdrive score"))
    elif cmd == "export-pretrained":
        from optdrive.experiments import pretrained

        pretrained.main(
            tyro.cli(pretrained.ExportPretrained, args=rest, prog="optdrive export-pretrained")
        )
    elif cmd == "archive":
        from optdrive.experiments import archive

        archive.main(tyro.cli(archive.Archive, args=rest, prog="optdrive archive"))
    else:
        print(f"optdrive: unknown command {cmd!r}; choose from {list(COMMANDS)}", file=sys.stderr)
        raise SystemExit(2)


if __name__ == "__main__":
    main()
