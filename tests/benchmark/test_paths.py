"""Both ways of driving a task give the same episodes: a JAX policy compiled with the
rollout, and the same policy as a NumPy callable on the vector env; the shipped smoke
scorecard reproduces from the shipped policies."""

import dataclasses
import math

import numpy as np
import pytest

from optdrive.benchmark import agents, reference, scoring, suite
from optdrive.sim import SimConfig
from optdrive.train.pretrained import load_pretrained

# a tiny overtaking task: compiles and runs in seconds
TINY = suite.Task(
    "tiny",
    "a short overtaking",
    SimConfig(scenario="overtaking", n_vehicles=2),
    suite.get_suite("smoke")[0].params.replace(max_steps=40),
    2,
    40,
    0,
)
SKIP = ("wall_s", "commit", "agent")


def close(a, b, where="", rel=1e-4):
    """Scores equal: counts exactly, floats to `rel` (two programs round differently)."""
    if isinstance(a, dict):
        assert a.keys() == b.keys(), where
        for k in a:
            if k not in SKIP:
                close(a[k], b[k], f"{where}.{k}", rel)
    elif isinstance(a, list):
        assert len(a) == len(b), where
        for i, (x, y) in enumerate(zip(a, b, strict=True)):
            close(x, y, f"{where}[{i}]", rel)
    elif isinstance(a, float) and isinstance(b, float):
        assert math.isclose(a, b, rel_tol=rel, abs_tol=rel * 1e-2), (where, a, b)
    else:
        assert a == b, (where, a, b)


@pytest.fixture(scope="module")
def hybrid():
    return load_pretrained("hybrid")


def test_a_callable_and_the_compiled_policy_drive_the_same_episodes(hybrid):
    """One compiled program and one vector env: the same score from either, the same
    score again from the same keys, another from other keys."""
    policy = agents.from_trained(hybrid, "hybrid")
    compiled = scoring.score(policy, (TINY,))
    assert compiled["tasks"]["tiny"]["change_rate"] > 0  # the probe measured something
    again = scoring.score(policy, (TINY,))
    assert again["tasks"] == compiled["tasks"] and again["overall"] == compiled["overall"]
    other = scoring.score(policy, (dataclasses.replace(TINY, seed=1),))
    assert other["tasks"] != compiled["tasks"]
    as_numpy = agents.from_callable(agents.policy_callable(hybrid), "hybrid", "numpy")
    close(compiled, scoring.score(as_numpy, (TINY,)))
    # without the safety layer (a traced parameter: the same vector env programs)
    off = scoring.score(as_numpy, (TINY,), safety=False)
    assert off["safety_layer"] is False and off["overall"]["intervention_rate"] is None
    assert off["tasks"]["tiny"]["collisions_per_1000_steps"] >= 0
    assert off["tasks"]["tiny"]["steps"] > 0


def test_a_callables_wrong_action_is_one_line_naming_it():
    def flat(obs):
        return np.zeros(obs.shape[0], np.float32)  # continuous needs (B, 2)

    with pytest.raises(ValueError, match=r"agent flat: returned actions of shape \(2,\)") as e:
        scoring.score(agents.from_callable(flat, "continuous", "flat"), (TINY,))
    assert "needs (2, 2) floats in [-1, 1]" in str(e.value) and "\n" not in str(e.value)

    def wide(obs):
        return np.full((obs.shape[0], 2), 3.0, np.float32)

    with pytest.raises(ValueError, match="agent wide: .*outside the action space") as e:
        scoring.score(agents.from_callable(wide, "continuous", "wide"), (TINY,))
    assert "\n" not in str(e.value)


@pytest.mark.slow  # the smoke suite, both paths (about two minutes on 2 cores)
def test_both_paths_agree_on_the_smoke_suite(hybrid):
    compiled = scoring.score(agents.from_trained(hybrid, "hybrid"), "smoke", reference=False)
    as_numpy = agents.from_callable(agents.policy_callable(hybrid), "hybrid", "numpy")
    close(compiled, scoring.score(as_numpy, "smoke", reference=False))


@pytest.mark.slow  # every reference driver on the smoke suite (minutes)
@pytest.mark.parametrize("driver", reference.REFERENCE_DRIVERS)
def test_the_shipped_smoke_scorecard_reproduces(driver):
    ref = reference.load_reference("smoke")["drivers"][driver]
    got = scoring.score(driver, "smoke", reference=False)
    close({k: ref[k] for k in ("tasks", "overall")}, {k: got[k] for k in ("tasks", "overall")})


@pytest.mark.slow  # two tasks of the full suite (a minute)
def test_the_shipped_full_scorecard_reproduces_on_its_lorry_and_cut_in_tasks():
    """The full scorecard is too long to redo in a test (12 min); these two tasks drive
    the simulator's least-travelled paths (lorries' steering limit, the cut-in), where a
    change would first show, as the lorry rows once went stale."""
    ref = reference.load_reference("full")["drivers"]["hybrid"]["tasks"]
    got = scoring.score("hybrid", "full", tasks=("traffic_lorry", "cut_in"), reference=False)
    assert set(got["tasks"]) == {"traffic_lorry", "cut_in"}
    close({k: ref[k] for k in got["tasks"]}, got["tasks"])
