"""The command line: render writes a video and metrics; bench uses one device per core."""

import json
import os
import subprocess
import sys

import pytest

from optdrive.cli import main


def test_render_writes_gif_and_metrics(tmp_path, capsys):
    out = tmp_path / "ride.gif"
    main(["render", "--steps", "20", "--out", str(out), "--json"])
    metrics = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert out.exists() and out.stat().st_size > 1000
    assert metrics["steps"] == 20 and metrics["ego_collision"] == 0.0


def test_bad_input_is_one_clear_error(tmp_path, capsys):
    with pytest.raises(SystemExit) as e:
        main(["render", "--steps", "0", "--out", str(tmp_path / "x.gif")])
    assert e.value.code == 2 and "steps=0" in capsys.readouterr().err


@pytest.mark.skipif((os.cpu_count() or 1) < 2, reason="needs two cores")
def test_bench_sim_splits_the_batch_over_the_cores():
    """Regression: a module-level jnp array once started the JAX backend at import, before
    the CLI could ask for one host device per core."""
    cmd = [sys.executable, "-m", "optdrive.cli", "bench", "sim", "--batch", "4", "--steps", "2"]
    env = {k: v for k, v in os.environ.items() if k != "XLA_FLAGS"}
    res = subprocess.run(
        [*cmd, "--repeats", "1", "--json"],
        capture_output=True,
        text=True,
        env=env,
        check=True,
        timeout=300,
    )
    out = json.loads(res.stdout.strip().splitlines()[-1])
    assert out["devices_used"] == 2 and out["finite"]
