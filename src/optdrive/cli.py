"""Command line: `optdrive render | bench sim`.

Each command is a typed dataclass whose field docstrings are the help text (tyro).
Heavy imports happen inside the commands so `--help` stays fast.
"""

from __future__ import annotations

import json
import os
import sys
from dataclasses import dataclass
from pathlib import Path

import tyro


@dataclass
class Render:
    """Roll out a driver on the simulator, write a GIF or MP4, print the episode metrics."""

    policy: str = "idm"
    """Ego driver: 'idm' (the IDM/MOBIL reference), 'random' or 'zero' (keep speed and lane)."""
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


def render(cmd: Render) -> dict:
    import jax

    from optdrive.sim import SimConfig
    from optdrive.sim.env import Env
    from optdrive.viz.rollout import episode_metrics, render_rollout, rollout

    if cmd.steps < 1:
        raise ValueError(f"steps={cmd.steps}: must be >= 1")
    env = Env(SimConfig(n_vehicles=cmd.vehicles, road=cmd.road, scenario=cmd.scenario))
    params = env.default_params
    key = jax.random.PRNGKey(cmd.seed)
    states, rewards, infos = rollout(env, cmd.policy, cmd.steps, key, mode=cmd.mode)
    path = render_rollout(env, states, rewards, params, cmd.out, every=cmd.every, infos=infos)
    metrics = {
        "policy": cmd.policy,
        "video": str(path),
        **episode_metrics(env, states, rewards, infos),
    }
    if cmd.json:
        print(json.dumps(metrics))
    else:
        print(f"wrote {path}")
        for k, v in metrics.items():
            print(f"  {k:24s} {v:.4g}" if isinstance(v, float) else f"  {k:24s} {v}")
    return metrics


BENCHES = ("sim", "safety")


def _bench(argv: list[str]) -> None:
    # imported here, after _use_all_cores: nothing may start the JAX backend before
    from optdrive.bench import SimBench, run_sim_bench
    from optdrive.bench_safety import SafetyBench, run_safety_bench

    benches = {"sim": (SimBench, run_sim_bench), "safety": (SafetyBench, run_safety_bench)}
    if not argv or argv[0] not in benches:
        print(f"usage: optdrive bench {{{','.join(BENCHES)}}} [options]", file=sys.stderr)
        raise SystemExit(2)
    cls, run = benches[argv[0]]
    run(tyro.cli(cls, args=argv[1:], prog=f"optdrive bench {argv[0]}"))


def _use_all_cores() -> None:
    """Expose one XLA host device per CPU core (before JAX starts its backend)."""
    flag = "--xla_force_host_platform_device_count"
    flags = os.environ.get("XLA_FLAGS", "")
    if flag not in flags:
        os.environ["XLA_FLAGS"] = f"{flags} {flag}={os.cpu_count() or 1}".strip()


COMMANDS = {"render": Render, "bench": None}


def main(argv: list[str] | None = None) -> None:
    argv = sys.argv[1:] if argv is None else list(argv)
    if not argv or argv[0] in ("-h", "--help"):
        print("usage: optdrive {render,bench} [options]   (optdrive CMD --help for more)")
        raise SystemExit(0 if argv else 2)
    cmd, rest = argv[0], argv[1:]
    try:
        if cmd == "bench":
            _use_all_cores()
            _bench(rest)
        elif cmd == "render":
            render(tyro.cli(Render, args=rest, prog="optdrive render"))
        else:
            print(
                f"optdrive: unknown command {cmd!r}; choose from {sorted(COMMANDS)}",
                file=sys.stderr,
            )
            raise SystemExit(2)
    except ValueError as e:  # bad input: one clear line, no traceback
        print(f"optdrive {cmd}: error: {e}", file=sys.stderr)
        raise SystemExit(2) from None


if __name__ == "__main__":
    main()
