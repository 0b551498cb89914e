"""Run logs (optdrive.train.logs): the TensorBoard scalars read back from the event file."""

import multiprocessing as mp
import multiprocessing.resource_tracker as rt
import struct

import numpy as np

from optdrive.train.logs import TensorBoard


def read_events(path):
    """Every Event of one event file (TFRecord: length, crc, data, crc)."""
    from tensorboardX.proto.event_pb2 import Event

    data, out, i = path.read_bytes(), [], 0
    while i < len(data):
        (n,) = struct.unpack("<Q", data[i : i + 8])
        out.append(Event.FromString(data[i + 12 : i + 12 + n]))
        i += 12 + n + 4
    return out


def tensorboard_scalars(logdir):
    """[(tag, step, value)] sorted, as TensorBoard shows the event files of logdir (oldest
    first): a later file's SessionLog START at step s drops the earlier events from s on."""
    files = sorted(logdir.glob("events.out.tfevents.*"), key=lambda p: p.stat().st_mtime_ns)
    out = []
    for path in files:
        for e in read_events(path):
            if e.HasField("session_log") and e.session_log.status == e.session_log.START:
                out = [x for x in out if x[1] < e.step]
            out += [(v.tag, e.step, v.simple_value) for v in e.summary.value]
    return sorted(out)


def _events(logdir):
    (path,) = logdir.glob("events.out.tfevents.*")
    return read_events(path)


def test_scalars_per_seed_and_their_mean_without_nan(tmp_path):
    tb = TensorBoard(tmp_path / "tb")
    tb.scalars("train", {"return": np.array([1.0, 3.0, np.nan]), "loss": 0.5}, 5000)
    tb.scalars("eval", {"actor_loss": np.array([np.nan, np.nan]), "q": np.nan}, 10000)
    tb.close()
    assert _events(tmp_path / "tb")[0].file_version == "brain.Event:2"
    assert tensorboard_scalars(tmp_path / "tb") == [
        ("train/loss", 5000, 0.5),
        ("train_mean/return", 5000, 2.0),
        ("train_seed0/return", 5000, 1.0),
        ("train_seed1/return", 5000, 3.0),
    ]


def test_a_resumed_log_starts_with_the_purge_step(tmp_path):
    """TensorBoard drops the earlier files' events from a SessionLog START's step on."""
    from tensorboardX.proto.event_pb2 import SessionLog

    tb = TensorBoard(tmp_path / "tb", purge_step=15001)
    tb.close()
    starts = [e for e in _events(tmp_path / "tb") if e.HasField("session_log")]
    assert [(e.step, e.session_log.status) for e in starts] == [(15001, SessionLog.START)]


def test_the_writer_holds_no_semaphores(tmp_path, monkeypatch):
    """A worker ended by SIGTERM must leave nothing for the resource tracker to report
    as leaked: the writer makes no multiprocessing objects."""
    # as in a sweep's worker: under 'spawn' (not 'fork') a semaphore is named and tracked
    before = mp.get_start_method(allow_none=True)
    mp.set_start_method("spawn", force=True)
    made = []
    monkeypatch.setattr(rt, "register", lambda name, rtype: made.append((name, rtype)))
    try:
        tb = TensorBoard(tmp_path / "tb")
        tb.scalars("train", {"return": np.ones(2)}, 1)
        tb.close()
    finally:
        mp.set_start_method(before, force=True)
    assert made == []


def test_two_writers_opened_in_one_second_keep_two_files(tmp_path):
    """A run resumed in the same process within the second its writer was opened (the
    Python API, a warm compile cache) must not truncate the first writer's events, and
    the names sort in opening order (TensorBoard applies a purge to the files before)."""
    first = TensorBoard(tmp_path)
    first.scalars("eval", {"return": 1.0}, step=1)
    first.scalars("eval", {"return": 1.5}, step=2)
    second = TensorBoard(tmp_path, purge_step=2)
    second.scalars("eval", {"return": 2.0}, step=2)
    first.close(), second.close()
    names = sorted(p.name for p in tmp_path.glob("events.out.tfevents.*"))
    assert len(names) == 2
    assert [e.step for e in read_events(tmp_path / names[0]) if e.summary.value] == [1, 2]
    assert tensorboard_scalars(tmp_path) == [("eval/return", 1, 1.0), ("eval/return", 2, 2.0)]
