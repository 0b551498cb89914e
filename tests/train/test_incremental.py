"""train/incremental.py: a checkpoint written as replay segments loads as the saved state,
bit for bit, across the ring buffer's wrap; a damaged one is refused by name."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from optdrive.train import checkpoint, incremental
from optdrive.train.incremental import Checkpointer
from optdrive.train.loop import make_train
from tests.train.conftest import tiny

pytestmark = pytest.mark.slow  # trains to write checkpoints

T, CAPACITY = 40, 50  # every episode adds 40 rows to a 50-row ring: it wraps from episode 2


def _assert_same(a, b):
    la, ta = jax.tree_util.tree_flatten_with_path(a)
    lb, tb = jax.tree_util.tree_flatten_with_path(b)
    assert ta == tb
    for (path, x), (_, y) in zip(la, lb, strict=True):
        np.testing.assert_array_equal(np.asarray(x), np.asarray(y), err_msg=str(path))


@pytest.fixture(scope="module")
def saved(tmp_path_factory):
    """A run of 4 episodes checkpointed after each; every save is loaded back at once."""
    out = tmp_path_factory.mktemp("incremental")
    cfg = tiny("options", episodes=4, episode_steps=T, warmup_steps=T, buffer_size=CAPACITY)
    trainer = make_train(cfg)
    key = jax.random.PRNGKey(0)
    template = trainer.state_shape(key)
    ck = Checkpointer(out, CAPACITY)
    seen = []

    def callback(kind, ts, m, n):
        if kind != "episode":
            return
        ck.save(ts, {"episode": n})
        back, meta = incremental.load(out, template)
        seen.append((n, jax.device_get(ts), back, meta, sorted(out.glob("replay/*.npz"))))

    trainer(key, callback=callback)
    return out, template, seen


def test_every_checkpoint_loads_as_the_state_it_saved(saved):
    _, _, seen = saved
    assert [n for n, *_ in seen] == [1, 2, 3, 4]
    for _n, ts, back, _meta, _files in seen:
        _assert_same(ts, back)


def test_a_checkpoint_writes_only_the_rows_added_since_the_last_one(saved):
    _, _, seen = saved
    for n, _ts, _back, meta, files in seen:
        segs = meta["replay"]["segments"]
        assert segs[-1]["hi"] == n * T and segs[-1]["hi"] - segs[-1]["lo"] == T
        # the live segments hold the last CAPACITY rows and no segment more
        assert segs[0]["lo"] <= max(0, n * T - CAPACITY) < segs[0]["hi"]
        assert [f.name for f in files] == [s["file"].split("/")[1] for s in segs]
    # episode 4: rows [80, 160) were written; [110, 160) are live, in segments 80-120-160
    assert [(s["lo"], s["hi"]) for s in seen[-1][3]["replay"]["segments"]] == [
        (80, 120),
        (120, 160),
    ]


def test_a_missing_or_damaged_segment_is_named(saved, tmp_path):
    import shutil

    out, template, seen = saved
    run = tmp_path / "run"
    shutil.copytree(out, run)
    seg = sorted(run.glob("replay/*.npz"))[0]
    seg.write_bytes(seg.read_bytes()[:200])
    with pytest.raises(ValueError, match=f"{seg.name}: corrupt checkpoint"):
        incremental.load(run, template)
    seg.unlink()
    with pytest.raises(ValueError, match=f"{seg.name}: replay segment missing"):
        incremental.load(run, template)


def test_a_whole_state_checkpoint_of_an_older_version_still_loads(saved, tmp_path):
    _, template, seen = saved
    ts = seen[-1][1]
    checkpoint.save(tmp_path / incremental.CHECKPOINT, ts, {"episode": 4})
    back, meta = incremental.load(tmp_path, template)
    assert meta == {"episode": 4}
    _assert_same(ts, back)
    assert isinstance(jax.tree_util.tree_leaves(back)[0], jnp.ndarray)
