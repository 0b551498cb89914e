"""Where a sweep's units run: worker processes on this machine, or a Ray cluster.

Both run the same function (`units.run_unit`) on the same arguments in fresh worker
processes, each with single-threaded XLA, so a unit's result does not depend on the
executor. The interface: submit(unit) -> handle, wait(handles, timeout) -> (done, pending),
result(handle), close(), and terminate() (Ctrl-C: stop now).

  local  one worker process per core (default: every core of this machine), each
         pinned to its own core
  ray    one Ray task per unit (1 CPU each) on the cluster at `address`, or on a local
         Ray instance started for the sweep; the output folder must be reachable by
         every node under the same path (a shared file system)
  inline the units one after the other in this process (tests, debugging)
"""

from __future__ import annotations

import concurrent.futures as cf
import multiprocessing as mp
import os

from optdrive import runtime
from optdrive.runtime.process import die_with_parent

EXECUTORS = ("local", "ray", "inline")
TERMINATE_S = 3.0  # how long stopped workers get to exit before they are killed


def _init_worker(cores, parent: int | None = None) -> None:
    if parent is not None:
        die_with_parent(parent)
    runtime.configure(single_thread=True)  # before the worker's first JAX computation
    core = cores.get()
    if core is not None and hasattr(os, "sched_setaffinity"):
        os.sched_setaffinity(0, {core})


class LocalExecutor:
    def __init__(self, workers: int = 0):
        avail = sorted(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else []
        n = workers or len(avail) or os.cpu_count() or 1
        ctx = mp.get_context("spawn")  # JAX is not fork-safe
        cores = ctx.Queue()
        for i in range(n):
            cores.put(avail[i % len(avail)] if avail else None)
        self.workers = n
        self._others = {p.pid for p in mp.active_children()}  # not ours to stop
        self.pool = cf.ProcessPoolExecutor(
            n, mp_context=ctx, initializer=_init_worker, initargs=(cores, os.getpid())
        )

    def submit(self, fn, *args):
        return self.pool.submit(fn, *args)

    def wait(self, handles, timeout: float | None = None):
        done, pending = cf.wait(handles, timeout, return_when=cf.FIRST_COMPLETED)
        return list(done), list(pending)

    def result(self, handle):
        return handle.result()

    def close(self):
        self.pool.shutdown(wait=True, cancel_futures=True)

    def terminate(self):
        """Stop now (Ctrl-C): cancel the queued units and end the running ones' workers;
        what they wrote (checkpoints, finished units) stays."""
        procs = [p for p in mp.active_children() if p.pid not in self._others]
        self.pool.shutdown(wait=False, cancel_futures=True)
        for p in procs:
            p.terminate()
        for p in procs:
            p.join(TERMINATE_S)
            if p.is_alive():
                p.kill()
                p.join()


class RayExecutor:
    def __init__(self, address: str | None = None, workers: int = 0):
        try:
            import ray
        except ImportError:
            raise ValueError(
                "executor='ray' needs the ray extra: pip install 'optdrive[ray]'"
            ) from None
        self.ray = ray
        kw = {"address": address} if address else {"num_cpus": workers or os.cpu_count() or 1}
        self.started = not ray.is_initialized()
        if self.started:
            ray.init(
                **kw,
                include_dashboard=False,
                log_to_driver=False,
                runtime_env={"env_vars": runtime.worker_env()},
            )
        self._remote = {}
        self._refs = set()

    def submit(self, fn, *args):
        remote = self._remote.get(fn)
        if remote is None:
            remote = self._remote[fn] = self.ray.remote(num_cpus=1, max_retries=0)(fn)
        ref = remote.remote(*args)
        self._refs.add(ref)
        return ref

    def wait(self, handles, timeout: float | None = None):
        done, pending = self.ray.wait(list(handles), num_returns=1, timeout=timeout)
        return done, pending

    def result(self, handle):
        self._refs.discard(handle)
        return self.ray.get(handle)

    def close(self):
        if self.started:
            self.ray.shutdown()

    def terminate(self):
        """Stop now (Ctrl-C): cancel every unfinished task (force: kill its worker)."""
        for ref in self._refs:
            try:
                self.ray.cancel(ref, force=True)
            except Exception:  # finished meanwhile, or the cluster is gone: nothing to stop
                pass
        self._refs.clear()
        self.close()


class _Done:
    def __init__(self, value=None, error=None):
        self.value, self.error = value, error


class InlineExecutor:
    """Runs each unit at submit, in this process."""

    def submit(self, fn, *args):
        try:
            return _Done(fn(*args))
        except Exception as e:  # re-raised by result(), like a worker's error
            return _Done(error=e)

    def wait(self, handles, timeout: float | None = None):
        return list(handles), []

    def result(self, handle):
        if handle.error is not None:
            raise handle.error
        return handle.value

    def close(self):
        pass

    def terminate(self):
        pass


def check_workers(workers: int) -> None:
    if workers < 0:
        raise ValueError(f"workers={workers}: must be >= 0 (0: one per core)")


def check_executor(name: str, address: str | None = None, workers: int = 0) -> None:
    check_workers(workers)
    if name not in EXECUTORS:
        raise ValueError(f"executor={name!r}: must be one of {EXECUTORS}")
    if address and name != "ray":
        raise ValueError(f"address={address!r}: only --executor ray takes an address")


def make_executor(name: str, address: str | None = None, workers: int = 0):
    check_executor(name, address, workers)
    if name == "local":
        return LocalExecutor(workers)
    if name == "ray":
        return RayExecutor(address, workers)
    return InlineExecutor()
