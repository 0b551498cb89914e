"""The one ego collision of the first paper run (before the safety fix of 2399fb7):
continuous, seed 9, the evaluation after episode 170, its episode 6, at step 4003, with no
bound violation. On the fixed code it has none. From the repository root:

    python docs/results/paper_collision/reproduce_collision.py
"""

from pathlib import Path

import jax
import numpy as np

from optdrive.train.policy import Run

run = Run.load(Path(__file__).parent / "train" / "continuous-g0", "170")
key = run.trainer.eval_key(jax.random.PRNGKey(run.config.seed), 170)
m = run.trainer.evaluate(run.params, key)  # the training loop's evaluation: (seeds, episodes)
c = np.asarray(m["collisions"])
print("(seed, episode) with an ego collision:", np.argwhere(c > 0).tolist())
for k in ("bound_violations", "other_collisions", "steps", "reward_mean", "speed_mean"):
    print(k, float(np.asarray(m[k])[9, 6]))
