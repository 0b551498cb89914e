"""experiments.beyond: a new setup judged beside the paper's on the same test episodes."""

import json

import numpy as np
import pytest

from optdrive.experiments import beyond

DENS = [1.0, 3.0, 5.0, 8.0, 12.0, 16.0]
PAPER = ("continuous", "options", "combined", "hybrid")
CRASH = "No crashes in training and evaluation"


def _seed(reward, selected, jerk, times):
    t = np.asarray(times, np.float64)
    return {
        "selected": selected,
        "density": {"reward_mean": list(map(float, reward))},
        "lane_changes": {
            "count": int(t.size),
            "sum": float(t.sum()),
            "sumsq": float((t * t).sum()),
            "overshoot_max": 0.0,
        },
        "overtaking": {"rms_jerk": jerk},
    }


def _results(idm, setups, dens=DENS):
    """setups: {name: (per-seed rewards (10, D), selected index, jerk, lane-change times)}."""
    tests = {"idm": {"density": {"densities": dens, "reward_mean": {"mean": list(idm)}}}}
    seeds = {"idm": {"reward_mean": list(idm)}}
    for s, (per, sel, jerk, times) in setups.items():
        tests[s] = {"density": {"densities": dens, "reward_mean": {"mean": per[sel].tolist()}}}
        seeds[s] = {"seeds": [_seed(r, k == sel, jerk, times) for k, r in enumerate(per)]}
    return {
        "sweep": {"setups": list(setups), "test_densities": dens},
        "tests": tests,
        "seeds": seeds,
        "claims": [{"claim": CRASH, "measured": "ego collisions: 0", "verdict": "holds"}],
    }


def _write(folder, data):
    folder.mkdir(parents=True)
    (folder / "results.json").write_text(json.dumps(data))


@pytest.fixture
def runs(tmp_path):
    rng = np.random.default_rng(0)
    idm = rng.uniform(0.85, 0.98, len(DENS))
    paper = {
        s: (idm + rng.normal(0, 0.01, (10, len(DENS))), 0, 3.0 + i, [5.0] * 4)
        for i, s in enumerate(PAPER)
    }
    _write(tmp_path / "paper", _results(idm, paper))
    return tmp_path, idm, rng


def test_a_setup_above_everything_is_best_and_passes_every_reward_criterion(runs):
    tmp, idm, rng = runs
    per = idm + 0.03 + rng.normal(0, 0.005, (10, len(DENS)))
    per[:2, 4:] = idm[4:] - 0.01  # two seeds below IDM/MOBIL at 12 and 16: 8 of 10 above
    _write(tmp / "run", _results(idm, {"cruise": (per, 5, 2.0, [4.9, 5.1, 5.0])}))
    res = beyond.judge(tmp / "run", tmp / "paper")
    saved = json.loads((tmp / "run" / "results.json").read_text())
    assert saved["best_setup"] == res["best_setup"] == "cruise"
    j = saved["beyond"]["setups"]["cruise"]
    assert all(j[k]["verdict"] == "holds" for k in j), j
    assert j["seeds_above_idm"]["at"] == {"12.0": 8, "16.0": 8}
    assert j["jerk"]["continuous"] == 3.0  # the paper's selected continuous seed
    assert j["idm_every_density"]["margins"]["16.0"] == pytest.approx(per[5, 5] - idm[5])
    assert "best **cruise**" in (tmp / "run" / "beyond.md").read_text()


def test_each_criterion_can_fail_on_its_own(runs):
    tmp, idm, rng = runs
    per = idm + 0.03 + rng.normal(0, 0.005, (10, len(DENS)))
    per[5, 0] = idm[0] - 0.001  # the selected seed below IDM/MOBIL at density 1
    per[:4, 5] = idm[5] - 0.01  # 6 of 10 seeds above at 16
    times = [4.5, 5.5, 3.0]  # mean 4.33 s
    _write(tmp / "run", _results(idm, {"cruise": (per, 5, 3.5, times)}))
    j = beyond.judge(tmp / "run", tmp / "paper")["beyond"]["setups"]["cruise"]
    fails = {k for k, v in j.items() if v["verdict"] != "holds"}
    assert fails == {"idm_every_density", "seeds_above_idm", "lane_change_time", "jerk"}


def test_refuses_runs_on_other_episodes_or_without_a_new_setup(runs):
    tmp, idm, rng = runs
    per = idm + rng.normal(0, 0.01, (10, len(DENS)))
    _write(tmp / "other", _results(idm + 1e-3, {"cruise": (per, 0, 2.0, [5.0])}))
    with pytest.raises(ValueError, match="different test episodes"):
        beyond.judge(tmp / "other", tmp / "paper")
    _write(tmp / "same", _results(idm, {"hybrid": (per, 0, 2.0, [5.0])}))
    with pytest.raises(ValueError, match="trains no setup beyond"):
        beyond.judge(tmp / "same", tmp / "paper")
    _write(tmp / "few", _results(idm[:3], {"cruise": (per[:, :3], 0, 2.0, [5.0])}, DENS[:3]))
    with pytest.raises(ValueError, match=r"not tested at the paper's densities \[8.0, 12.0"):
        beyond.judge(tmp / "few", tmp / "paper")
