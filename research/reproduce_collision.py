"""The one ego collision of the first paper run (before the safety fix of 2399fb7):
continuous, seed 9, the evaluation after episode 170, its episode 6, at step 4003, with no
bound violation. On the fixed code it has none. From the repository root:

    python -m research.reproduce_collision

reruns that evaluation (the training loop's, all 10 seeds x 10 episodes of 5000 steps)
from the parameters archived in docs/results/paper_collision. `--seed`, `--episodes` and
`--steps` drive one seed, the first episodes or their first steps of the same evaluation
(`--seed 9 --episodes 7` replays the case alone; JAX's partitionable threefry, its
default, makes split(key, m) the first m keys of split(key, n)).
"""

import argparse

import jax
import numpy as np

from optdrive.train.evaluate import make_evaluator
from optdrive.train.trained import TrainedRun
from research import RESULTS

RUN = RESULTS / "paper_collision" / "train" / "continuous-g0"
EVALUATION, SEED, EPISODE = 170, 9, 6
"""The evaluation (after that many episodes), the seed and its episode that collided."""
SHOWN = ("bound_violations", "other_collisions", "steps", "reward_mean", "speed_mean")


def evaluate(seed: int | None = None, episodes: int | None = None, steps: int | None = None):
    """(seeds evaluated, metrics (S, E)) of the evaluation after EVALUATION episodes."""
    run = TrainedRun.load(RUN, str(EVALUATION))
    key = run.trainer.eval_key(jax.random.PRNGKey(run.config.seed), EVALUATION)
    if seed is None and episodes is None and steps is None:
        # the training loop's evaluation itself: (seeds, episodes)
        return run.seeds, run.trainer.evaluate(run.params, key)
    if seed is not None:
        run = run.only(run.seeds.index(seed))
    he, c = run.trainer.henv, run.config
    ev = make_evaluator(he, run.learner, steps or c.eval_len, episodes or c.eval_episodes)
    return run.seeds, jax.jit(jax.vmap(lambda ls: ev(ls, key)))(run.params)


def main(argv=None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seed", type=int, help="this seed only (default: all ten)")
    ap.add_argument("--episodes", type=int, help="episodes per seed (default: the run's 10)")
    ap.add_argument("--steps", type=int, help="steps per episode (default: the run's 5000)")
    a = ap.parse_args(argv)
    seeds, m = evaluate(a.seed, a.episodes, a.steps)
    m = {k: np.asarray(v) for k, v in m.items()}
    hits = [[seeds[s], int(e)] for s, e in np.argwhere(m["collisions"] > 0)]
    print("(seed, episode) with an ego collision:", hits)
    if SEED in seeds and EPISODE < m["collisions"].shape[1]:
        for k in SHOWN:
            print(k, float(m[k][seeds.index(SEED), EPISODE]))
    return {"seeds": list(seeds), "collisions": hits, "metrics": m}


if __name__ == "__main__":
    main()
