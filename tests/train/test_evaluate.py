"""train/evaluate.py: several drivers in one program give what separate programs give."""

import numpy as np
import pytest

from optdrive.train.pretrained import load_pretrained

pytestmark = pytest.mark.slow  # compiles training and evaluation programs


def test_a_tuple_of_policies_equals_separate_evaluations():
    run = load_pretrained("options")
    kw = {"episodes": 2, "steps": 40, "seed": 3}
    both = run.evaluate(policy=("greedy", "random"), **kw)
    for i, name in enumerate(("greedy", "random")):
        alone = run.evaluate(policy=name, **kw)
        assert set(alone) == set(both)
        for k, v in alone.items():
            np.testing.assert_allclose(both[k][:, i], v, rtol=1e-5, atol=1e-5, err_msg=k)
    # the index does pick: the random master drives otherwise than the greedy one
    g, r = both["return"][:, 0], both["return"][:, 1]
    assert not np.allclose(g, r)


def test_an_unknown_policy_in_a_tuple_is_named():
    run = load_pretrained("options")
    with pytest.raises(ValueError, match="'best'"):
        run.evaluate(policy=("greedy", "best"), episodes=1, steps=5)
