"""`bench sim` and `bench safety` say what they measured as they go (on stderr: stdout
stays the table or one JSON object); the measurements are stubbed, what is tested is the
loop around them."""

import json

import numpy as np
import pytest

from optdrive.bench import safety, sim


def test_bench_sim_prints_a_line_per_configuration_and_one_json_object(monkeypatch, capsys):
    seen = []

    def fake(vehicles, batch, steps, neighbours, repeats, devices):
        seen.append((batch, neighbours))
        return {"env_steps_per_s": 1000.0 * batch, "device": "cpu", "batch": batch}

    monkeypatch.setattr(sim, "sim_throughput", fake)
    sim.run_sim_bench(sim.SimBench(batch=4, neighbours="both", json=True))
    out, err = capsys.readouterr()
    assert seen == [(4, "sorted"), (4, "pairwise")]
    assert err.splitlines() == [
        "bench sim: 1/2 batch 4, sorted: 4,000 steps/s",
        "bench sim: 2/2 batch 4, pairwise: 4,000 steps/s",
    ]
    assert len(out.splitlines()) == 1 and json.loads(out)["batch"] == 4


@pytest.mark.parametrize("batch", [0, -3])
def test_bench_sim_refuses_a_batch_below_one(batch):
    """0 is not 'unset' (that is leaving --batch out)."""
    with pytest.raises(ValueError, match=f"batch={batch}"):
        sim.run_sim_bench(sim.SimBench(batch=batch))


def test_bench_safety_prints_a_line_per_group_and_driver(monkeypatch, capsys):
    def fake_runner(env, driver, steps):
        def run(keys, params):
            n = keys.shape[0]
            return np.zeros((n, 6), np.int32), np.zeros(n, np.float32)

        return run

    monkeypatch.setattr(safety, "_cell_runner", fake_runner)
    cfg = safety.SafetyBench(
        steps=100, densities=(2.0,), roads=("circuit",), envs=1, drivers=("options", "idm"),
        json=True,
    )  # fmt: skip
    out = safety.run_safety_bench(cfg)
    stdout, err = capsys.readouterr()
    lines = err.splitlines()
    # (density 2, cut-in) x (options, idm with safety on; options with it off)
    assert len(lines) == 2 * 3 and all(x.startswith("bench safety: ") for x in lines), lines
    assert lines[0].startswith("bench safety: 1/6 circuit density 2, options (safety on)")
    assert "cut_in, options (safety off)" in lines[-1]
    assert json.loads(stdout)["benchmark"] == "safety" and len(out["cells"]) == 6


def test_bench_safety_flag_reads_naturally():
    """--safety-off-too / --no-safety-off-too, not --no-no-safety-too."""
    import tyro

    cfg = tyro.cli(safety.SafetyBench, args=["--no-safety-off-too"])
    assert cfg.safety_off_too is False
    assert tyro.cli(safety.SafetyBench, args=[]).safety_off_too is True
