"""`reproduce`: run a sweep's units on an executor, skipping finished ones, then report.

Training units of all setups start at once (as many at a time as the executor has
workers); a setup's test unit starts when all its seed groups are trained, the test of
its shipped policy when that test is done; the IDM/MOBIL test needs nothing. Every unit
start and end is appended to units/log.jsonl.
"""

from __future__ import annotations

import json
import os
import sys
import time
from pathlib import Path

from optdrive.experiments.config import IDM, Sweep
from optdrive.experiments.executors import check_executor, make_executor
from optdrive.experiments.progress import Display, WallPace, training_eta, unit_status
from optdrive.experiments.provenance import check_finished_units
from optdrive.experiments.units import UNIT_DIR, finished, load_sweep, run_unit

POLL_S = 2.0  # how often the progress view reads the running units' logs


def _stream(echo):
    """The stream `echo` prints to (the CLI's is stdout, or stderr with --json)."""
    return getattr(echo, "stream", sys.stdout)


def check_sweep_file(out: Path, sweep: Sweep) -> None:
    """Write out/sweep.json, or check that the sweep there is this one (resume)."""
    from optdrive.train.checkpoint import atomic_write_text
    from optdrive.train.run import config_diff

    path = out / "sweep.json"
    given = json.loads(sweep.to_json())
    if path.exists():
        # through Sweep: fields added since it was written read as their defaults
        have = json.loads(load_sweep(out).to_json())
        diff = config_diff(have, given, label="sweep")
        if diff:
            raise ValueError(f"{out}: holds another sweep; it differs in " + "; ".join(diff))
        return
    out.mkdir(parents=True, exist_ok=True)
    atomic_write_text(path, sweep.to_json())


def _log(out: Path, event: dict) -> None:
    path = out / UNIT_DIR / "log.jsonl"
    path.parent.mkdir(parents=True, exist_ok=True)
    with open(path, "a") as f:
        f.write(json.dumps(event) + "\n")


def run_units(
    sweep: Sweep, out: Path, executor: str = "local", address: str | None = None,
    workers: int = 0, echo=print, compile_cache: str | None = "", progress: bool = False,
    allow_code_change: bool = False,
) -> dict:  # fmt: skip
    """Run every unfinished unit of `sweep` into `out`; returns {unit name: result}.

    compile_cache: folder of JAX's persistent compilation cache shared by the units
    ("": out/.jax_cache; None: no cache). progress: show the running units' progress
    through `echo`'s stream (experiments.progress). allow_code_change: resume although
    finished units ran on other result code (experiments.provenance); refused otherwise."""
    out = Path(out)
    check_executor(executor, address, workers)  # before anything is written
    if compile_cache == "":
        compile_cache = str(out.resolve() / ".jax_cache")
    check_sweep_file(out, sweep)
    units = sweep.units()
    results = {u.name: finished(out, u) for u in units}
    todo = [u for u in units if results[u.name] is None]
    if todo:  # a finished sweep only reports what it holds
        check_finished_units(results, allow_code_change, echo)
    echo(f"{out}: {len(units) - len(todo)} of {len(units)} units done, {len(todo)} to run")
    if not todo:
        return results
    pid, since = os.getpid(), time.time()

    def ready(u) -> bool:
        if u.kind == "train" or u.setup == IDM:
            return True
        # a shipped policy's test waits for its setup's own test: it then finds the test
        # programs compiled (the shared compile cache) and fills the cores at the end
        needs = "test" if u.kind == "shipped" else "train"
        return all(
            results[v.name] is not None for v in units if v.kind == needs and v.setup == u.setup
        )

    ex = make_executor(executor, address, workers)
    running, spec = {}, sweep.to_dict()
    view = Display(len(units), len(units) - len(todo), echo, _stream(echo)) if progress else None
    say = view.say if view else echo
    pace = WallPace(sweep)
    stopped = False
    try:
        while todo or running:
            for u in [u for u in todo if ready(u)]:
                todo.remove(u)
                _log(out, {"event": "start", "unit": u.name, "pid": pid, "time": time.time()})
                running[ex.submit(run_unit, str(out), spec, u, compile_cache)] = u
            if not running:
                raise RuntimeError(f"units {[u.name for u in todo]} can never start")
            done, _ = ex.wait(list(running), POLL_S if view else None)
            for h in done:
                u = running.pop(h)
                results[u.name] = ex.result(h)
                _log(out, {"event": "end", "unit": u.name, "pid": pid, "time": time.time()})
                say(f"  done {u.name} ({results[u.name]['unit_wall_s']:.0f} s)")
                if view:
                    view.unit_done()
            if view and running:
                now = time.monotonic()
                statuses = {
                    u.name: pace.observe(u.name, unit_status(out, sweep, u, since), now)
                    for u in running.values()
                }
                queued = sum(u.kind == "train" for u in todo)
                n = getattr(ex, "workers", None) or workers or os.cpu_count() or 1
                eta = training_eta(statuses, queued, sweep.train.episodes, n)
                training = queued or any(u.kind == "train" for u in running.values())
                view.update(statuses, eta, training_done=not training)
    except KeyboardInterrupt:  # Ctrl-C: stop the running units now, not after they end
        stopped = True
        ex.terminate()
        raise
    finally:
        if view:
            view.close()
        if not stopped:
            ex.close()
    return results


def reproduce(
    sweep: Sweep, out: Path, executor: str = "local", address: str | None = None,
    workers: int = 0, echo=print, compile_cache: str | None = "", progress: bool = False,
    allow_code_change: bool = False,
) -> dict:  # fmt: skip
    """Run the sweep (resuming a partial one in `out`) and write its report; returns
    the report's results dict (also out/results.json). A sweep with no unit left to run
    only redraws its report (after a change to the report or the metrics), which keeps
    the invocation wall-clock of the results.json there: that of the invocation that ran
    units."""
    from optdrive.experiments.report import write_report

    out = Path(out)
    redraw = (out / "sweep.json").exists() and all(
        finished(out, u) is not None for u in sweep.units()
    )
    t0 = time.perf_counter()
    results = run_units(
        sweep, out, executor, address, workers, echo, compile_cache, progress, allow_code_change
    )
    wall = time.perf_counter() - t0
    if redraw and (out / "results.json").exists():
        wall = json.loads((out / "results.json").read_text()).get("invocation_wall_s", wall)
    return write_report(Path(out), sweep, results, invocation_wall_s=wall, executor=executor)
