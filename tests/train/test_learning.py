"""Each setup learns: on light traffic and a short budget, its greedy policy beats both its
own random master and its untrained self by margins a learner that does not learn (or
learns the wrong sign) does not reach.

Budget: the quick reproduction's, with 2 seeds x 30 episodes x 1000 steps; the paper's
gamma = 0.99 and tau = 1e-3 need ~1e5 steps to move, so it uses gamma 0.95, tau 0.05 and
learning rates 1e-3.
Scores are mean rewards per step (1 is the best), averaged over 8 evaluation episodes of
500 steps, 2 seeds and the evaluations in the last third of training.
"""

import jax
import numpy as np
import pytest

from optdrive.experiments.config import budget_sweep
from optdrive.train import make_train

MARGIN_RANDOM = 0.04
MARGIN_UNTRAINED = 0.02


def budget(setup):
    """The quick reproduction budget's training protocol, with 2 seeds."""
    return budget_sweep("quick").train.replace(setup=setup, seeds=2)


@pytest.mark.parametrize("setup", ["continuous", "options", "combined", "hybrid"])
def test_learns_beyond_random_and_untrained(setup):
    tr = make_train(budget(setup))
    key = jax.random.PRNGKey(0)
    evals = {}

    def record(kind, ts, m, n):
        if kind == "eval":
            evals[n] = float(np.mean(m["reward_mean"]))
            assert int(np.sum(m["collisions"])) == 0, f"collision in evaluation {n}"
        else:
            assert int(np.sum(m["collisions"])) == 0, f"collision in training episode {n}"

    ts, _ = tr(key, callback=record)
    rnd = tr.evaluate(ts.seeds.learner, tr.eval_key(key, tr.config.episodes), policy="random")
    random_score = float(np.mean(rnd["reward_mean"]))
    learned = float(np.mean([v for n, v in evals.items() if n >= 20]))
    print(f"{setup}: learned {learned:.3f} random {random_score:.3f} untrained {evals[0]:.3f}")
    assert learned >= random_score + MARGIN_RANDOM, (learned, random_score)
    assert learned >= evals[0] + MARGIN_UNTRAINED, (learned, evals[0])
