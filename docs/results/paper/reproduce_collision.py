"""The one ego collision of the paper run so far: continuous, seed 9, the evaluation after
episode 170, its episode 6, at step 4003, with no bound violation. From the repository root:

    cp -r docs/results/paper runs/paper && python docs/results/paper/reproduce_collision.py
"""

import jax
import numpy as np

from optdrive.train.policy import Run

run = Run.load("runs/paper/train/continuous-g0", "170")
key = run.trainer.eval_key(jax.random.PRNGKey(run.config.seed), 170)
m = run.trainer.evaluate(run.params, key)  # the training loop's evaluation: (seeds, episodes)
c = np.asarray(m["collisions"])
print("(seed, episode) with an ego collision:", np.argwhere(c > 0).tolist())
for k in ("bound_violations", "other_collisions", "steps", "reward_mean", "speed_mean"):
    print(k, float(np.asarray(m[k])[9, 6]))
