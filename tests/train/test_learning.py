"""Each setup learns: on light traffic and a short budget, its greedy policy beats both its
own random master and its untrained self by margins a learner that does not learn (or
learns the wrong sign) does not reach.

Budget: the quick reproduction's, with 6 seeds x 30 episodes x 1000 steps; the paper's
gamma = 0.99 and tau = 1e-3 need ~1e5 steps to move, so it uses gamma 0.95, tau 0.05 and
learning rates 1e-3.
Scores are mean rewards per step (1 is the best), averaged over 8 evaluation episodes of
500 steps, the seeds and the evaluations in the last third of training; the random master
and the untrained learner are scored on the same episodes as the learned policy (a paired
comparison: the episodes' difficulty varies more than the policies do).
Margins: a learner that does not learn scores like its untrained self, below or near the
random master (options over keys 0-3: untrained .72-.80, random .77-.81). The options
learner's margin is the narrowest and its seeds spread most: on this budget a seed may not
have learned yet. At key 0 its seeds scored .844 .805 .773 .720 .831 .832 (and .831 .790 for
seeds 6, 7; untrained .831 .743 .819 .480 .817 .795): with 4 seeds the mean beat random by
only .010 < 0.02, with 6 by .026 and the untrained by .053; keys 1-3 beat random by .066 to
.077 with 4 seeds. A rounding-level change of the compiled code (e.g. XLA's) redraws these
numbers, hence 6 seeds.
"""

import jax
import numpy as np
import pytest

from optdrive.experiments.config import budget_sweep
from optdrive.train import make_train

MARGIN_RANDOM = 0.02
MARGIN_UNTRAINED = 0.02
SEEDS = 6


def budget(setup):
    """The quick reproduction budget's training protocol, with SEEDS seeds."""
    return budget_sweep("quick").train.replace(setup=setup, seeds=SEEDS)


@pytest.mark.slow  # 6 seeds x 30 episodes x 1000 steps per setup
@pytest.mark.parametrize("setup", ["continuous", "options", "combined", "hybrid"])
def test_learns_beyond_random_and_untrained(setup):
    tr = make_train(budget(setup))
    key = jax.random.PRNGKey(0)
    untrained_ls = tr.init(key).seeds.learner
    scores = {"learned": [], "random": [], "untrained": []}

    def score(m):
        return float(np.mean(m["reward_mean"]))

    def record(kind, ts, m, n):
        assert int(np.sum(m["collisions"])) == 0, f"collision in {kind} {n}"
        if kind == "eval" and n >= 20:  # paired: all three on this evaluation's episodes
            k = tr.eval_key(key, n)
            scores["learned"].append(score(m))
            scores["random"].append(score(tr.evaluate(ts.seeds.learner, k, policy="random")))
            scores["untrained"].append(score(tr.evaluate(untrained_ls, k)))

    tr(key, callback=record)
    learned, random_score, untrained = (float(np.mean(v)) for v in scores.values())
    print(f"{setup}: learned {learned:.3f} random {random_score:.3f} untrained {untrained:.3f}")
    assert learned >= random_score + MARGIN_RANDOM, (learned, random_score)
    assert learned >= untrained + MARGIN_UNTRAINED, (learned, untrained)
