"""Codec: transition dicts packed into one float row and one int row, and back, exactly."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from optdrive.agents.codec import Codec
from optdrive.agents.config import AgentConfig
from optdrive.agents.registry import SETUPS, make_learner

EXAMPLE = {
    "obs": jnp.zeros(5, jnp.float32),
    "grid": jnp.zeros((2, 3), jnp.float32),
    "empty": jnp.zeros(0, jnp.float32),
    "reward": jnp.zeros((), jnp.float32),
    "a_disc": jnp.zeros((), jnp.int32),
    "terminated": jnp.zeros((), bool),
    "one": jnp.zeros(1, bool),
    "mask6": jnp.zeros(6, bool),
    "mask16": jnp.zeros(16, bool),
    "mask31": jnp.zeros(31, bool),
}


def random_like(example, lead, rng):
    out = {}
    for name, x in example.items():
        shape = lead + tuple(x.shape)
        if jnp.issubdtype(x.dtype, jnp.floating):
            v = rng.normal(size=shape) * 10.0 ** rng.integers(-20, 20, size=shape)
            out[name] = v.astype(np.float32)
        elif x.dtype == jnp.bool_:
            out[name] = rng.uniform(size=shape) < 0.5
        else:
            info = np.iinfo(np.int32)
            out[name] = rng.integers(info.min, info.max, size=shape, endpoint=True, dtype=np.int32)
    return out


def assert_same(decoded, original, example):
    assert decoded.keys() == original.keys()
    for name, x in original.items():
        d = np.asarray(decoded[name])
        assert d.dtype == np.asarray(example[name]).dtype, name
        assert d.shape == x.shape, name
        np.testing.assert_array_equal(d, x, err_msg=name)


@pytest.mark.parametrize("lead", [(), (7,), (3, 4)])
def test_codec_round_trips_exactly(lead):
    codec = Codec(EXAMPLE)
    t = random_like(EXAMPLE, lead, np.random.default_rng(len(lead)))
    t["mask31"][..., :] = True  # every bit, the top one included
    t["mask16"].reshape(-1, 16)[0] = False
    rows = codec.encode(t)
    assert rows["f"].shape == lead + (5 + 6 + 0 + 1,) and rows["f"].dtype == jnp.float32
    assert rows["i"].shape == lead + (6,) and rows["i"].dtype == jnp.int32
    assert codec.widths == {"f": 12, "i": 6}
    assert_same(codec.decode(rows), t, EXAMPLE)


def test_codec_is_jittable_and_matches_example_rows():
    codec = Codec(EXAMPLE)
    t = random_like(EXAMPLE, (5,), np.random.default_rng(9))
    rows = jax.jit(codec.encode)(t)
    ex = codec.example_rows()
    assert rows["f"].shape[-1:] == ex["f"].shape and rows["i"].shape[-1:] == ex["i"].shape
    assert_same(jax.jit(codec.decode)(rows), t, EXAMPLE)


@pytest.mark.parametrize("setup", SETUPS)
def test_codec_round_trips_each_learners_transition(setup):
    learner = make_learner(setup, AgentConfig(), 9)
    example = learner.example_transition()
    codec = Codec(example)
    t = random_like(example, (11,), np.random.default_rng(3))
    assert_same(codec.decode(codec.encode(t)), t, example)


def test_codec_rejects_wide_bool_vectors_and_bad_fields():
    with pytest.raises(ValueError, match="wide"):
        Codec({"wide": jnp.zeros(32, bool)})
    with pytest.raises(ValueError, match="ints"):
        Codec({"x": jnp.zeros(1), "ints": jnp.zeros(2, jnp.int32)})
