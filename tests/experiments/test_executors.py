"""Executors stop at once when told to (Ctrl-C): running units are ended, not waited for."""

import multiprocessing as mp
import time

import psutil

from optdrive.experiments import executors


def test_local_terminate_ends_a_running_unit_and_its_worker():
    ex = executors.LocalExecutor(workers=1)
    try:
        h = ex.submit(time.sleep, 3600)  # a unit that would run for an hour
        done, pending = ex.wait([h], timeout=0.1)
        assert done == [] and pending == [h]
        workers = [psutil.Process(p.pid) for p in mp.active_children()]
        assert workers
        ex.terminate()
        _, alive = psutil.wait_procs(workers, timeout=60)
        assert not alive, alive
    finally:
        ex.terminate()


def test_ray_terminate_cancels_every_unfinished_task():
    calls = []

    class FakeRay:
        def cancel(self, ref, force=False):
            calls.append(("cancel", ref, force))
            if ref == "gone":
                raise ValueError("finished meanwhile")

        def shutdown(self):
            calls.append(("shutdown",))

    ex = executors.RayExecutor.__new__(executors.RayExecutor)
    ex.ray, ex.started, ex._refs = FakeRay(), True, {"a", "gone"}
    ex.terminate()
    assert sorted(c for c in calls if c[0] == "cancel") == [
        ("cancel", "a", True),
        ("cancel", "gone", True),
    ]
    assert calls[-1] == ("shutdown",) and not ex._refs
