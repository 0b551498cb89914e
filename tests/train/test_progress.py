"""A bare `make_train(config)(key)` says it is compiling and shows its progress; a run with
a callback (the CLI's `RunWriter`) is left to draw its own."""

from types import SimpleNamespace

import numpy as np

from optdrive.train.loop import Trainer
from tests.train.conftest import tiny


def _fake_trainer(episodes=3, eval_every=2):
    """A real Trainer whose compiled programs are replaced by cheap stand-ins: what is
    tested is the Python loop of __call__, not the programs (tests/train/test_loop.py)."""
    tr = Trainer(tiny("options", episodes=episodes, eval_every=eval_every))

    def state(n):
        return SimpleNamespace(episode=np.int32(n), seeds=SimpleNamespace(learner=None))

    tr.init = lambda key: state(0)
    tr.episode = lambda ts: (state(int(ts.episode) + 1), {"return": np.full(2, 5.0)})
    tr.evaluate = lambda ls, key: {"reward_mean": np.full((2, 4), 0.25)}
    return tr


def test_a_bare_call_shows_compiling_then_progress(capsys):
    ts, history = _fake_trainer()(np.zeros(2, np.uint32))
    err = capsys.readouterr().err
    assert int(ts.episode) == 3 and len(history) == 3
    assert "compiling…" in err  # before the first episode ends
    assert "3/3" in err and "ret 5.0" in err and "eval 0.250" in err
    # "compiling" is replaced once an episode has run
    assert err.rindex("compiling…") < err.index("ret 5.0")


def test_with_a_callback_no_bar_unless_asked(capsys):
    seen = []
    tr = _fake_trainer()
    tr(np.zeros(2, np.uint32), callback=lambda kind, ts, m, n: seen.append((kind, n)))
    assert capsys.readouterr().err == ""
    # evaluation before training, every eval_every episodes and at the end
    assert seen == [("eval", 0), ("episode", 1), ("episode", 2), ("eval", 2),
                    ("episode", 3), ("eval", 3)]  # fmt: skip
    tr(np.zeros(2, np.uint32), callback=lambda *a: None, progress=True)
    assert "3/3" in capsys.readouterr().err


def test_no_bar_when_turned_off(capsys):
    _fake_trainer()(np.zeros(2, np.uint32), progress=False)
    assert capsys.readouterr().err == ""


def test_the_rate_counts_the_bars_own_episodes_after_its_first(capsys):
    """A resumed run's bar divides the steps of the episodes it saw by their wall-clock,
    not all the run's steps by this process's time; and not the first episode it saw,
    which compiles."""
    from optdrive.train.progress import TrainProgress

    c = tiny("options", episodes=6)
    bar = TrainProgress(c, start_episode=3)
    bar.episode({"return": np.zeros(2)}, 4, 30.0)  # compiled: 30 s
    first = capsys.readouterr().err
    bar.episode({"return": np.zeros(2)}, 5, 2.0)
    bar.episode({"return": np.zeros(2)}, 6, 2.0)
    bar.close()
    assert "seed-steps/s" not in first  # no rate from the compiling episode alone
    rate = 2 * c.seeds * c.episode_steps / 4.0
    assert f"{rate:,.0f} seed-steps/s" in capsys.readouterr().err
