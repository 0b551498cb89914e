"""Stable-Baselines3 PPO on optdrive's vector env, scored on the benchmark.

    pip install -e ".[sb3]"
    python examples/sb3_ppo.py                          # OUT/model.zip, then the smoke table
    python examples/sb3_ppo.py --timesteps 4096 --out runs/sb3_small --json   # OUT/score.json too

It trains PPO (a Gaussian MLP policy) in the continuous mode, x in [-1, 1]^2 mapped onto
the safety bounds, through `optdrive.sb3.SB3VecEnv` (SB3's VecEnv over the batched
`HighwayVectorEnv`: one jitted call steps every env, and ended episodes report their last
observation and whether they were cut by the step limit, so PPO bootstraps there). The
continuous mode because SB3's PPO takes Box and Discrete actions but not the hybrid mode's
Tuple; the options and combined modes train with sb3-contrib's MaskablePPO on the same
adapter (its action_masks). Traffic is the mix the shipped policies trained on.

Then it saves OUT/model.zip and scores it with `optdrive.benchmark` beside the reference
drivers (IDM/MOBIL and the shipped policies). The command line does the same:

    optdrive score --sb3 OUT/model.zip --algo PPO --suite smoke

The default budget (100k steps) trains in about 3 min on 2 shared cores (5.5 min with
scoring and compilation) and lifts the training reward per step from 0.83 to about 0.91;
the table shows how far that is from the reference drivers.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np
from stable_baselines3 import PPO
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.vec_env import VecMonitor

from optdrive import EnvParams, benchmark
from optdrive.benchmark.suite import TEST_TRAFFIC
from optdrive.sb3 import make_vec_env
from optdrive.sim.config import traffic_mix


class Progress(BaseCallback):
    """One line per rollout: steps so far and the mean return of the last episodes."""

    def _on_step(self) -> bool:
        return True

    def _on_rollout_end(self) -> None:
        eps = [e["r"] / e["l"] for e in self.model.ep_info_buffer]
        per_step = f"{np.mean(eps):.3f}" if eps else "-"
        print(f"steps {self.num_timesteps:>8,}  reward per step {per_step}", flush=True)


def main(argv=None) -> dict:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--timesteps", type=int, default=100_000, help="PPO's env steps")
    p.add_argument("--envs", type=int, default=16, help="envs stepped together")
    p.add_argument("--episode-steps", type=int, default=500, help="training episode length")
    p.add_argument("--out", type=Path, default=Path("runs/sb3_ppo"), help="output folder")
    p.add_argument("--suite", default="smoke", help="benchmark suite to score on")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--json", action="store_true", help="also write OUT/score.json")
    args = p.parse_args(argv)
    if args.timesteps < 1 or args.envs < 1 or args.episode_steps < 1:
        p.error("--timesteps, --envs and --episode-steps must be >= 1")

    params = traffic_mix(EnvParams(), TEST_TRAFFIC).replace(max_steps=args.episode_steps)
    venv = VecMonitor(make_vec_env(args.envs, mode="continuous", params=params))
    # short rollouts: a tiny budget still makes one update
    n_steps = max(8, min(256, args.timesteps // args.envs))
    model = PPO(
        "MlpPolicy",
        venv,
        n_steps=n_steps,
        batch_size=min(256, n_steps * args.envs),
        n_epochs=5,
        learning_rate=3e-4,
        gamma=0.99,
        # std 0.37 at first: exploration that still keeps to a lane
        policy_kwargs={"log_std_init": -1.0},
        seed=args.seed,
        device="cpu",
        verbose=0,
    )
    t0 = time.perf_counter()
    model.learn(args.timesteps, callback=Progress())
    print(f"trained {model.num_timesteps:,} steps in {time.perf_counter() - t0:.0f} s")
    args.out.mkdir(parents=True, exist_ok=True)
    path = args.out / "model.zip"
    model.save(path)
    venv.close()
    print(f"saved {path}")

    result = benchmark.score(benchmark.from_sb3(path, "PPO"), args.suite)
    print(benchmark.table(result))
    if args.json:
        (args.out / "score.json").write_text(json.dumps(result, indent=1, allow_nan=False))
        print(f"wrote {args.out / 'score.json'}")
    return result


if __name__ == "__main__":
    main()
