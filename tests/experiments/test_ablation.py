"""experiments.ablation: variants' flags, margins over IDM/MOBIL, the side-by-side report."""

import json

import numpy as np
import pytest

from optdrive.experiments import ablation
from optdrive.experiments.claims import HOLDS, INCONCLUSIVE
from optdrive.experiments.config import Overrides


def test_variant_overrides_apply_and_refuse_a_clash():
    ours, plain = ablation.variants("choices")
    o = ablation.variant_overrides(Overrides(episodes=100), plain)
    assert (o.episodes, o.traffic, o.keep_right_rule) == (100, "mixed", 0.0)
    assert ablation.variant_overrides(Overrides(traffic="fast"), ours).traffic == "fast"
    with pytest.raises(ValueError, match="traffic: set by the ablation's variant 'plain'"):
        ablation.variant_overrides(Overrides(traffic="fast"), plain)
    with pytest.raises(ValueError, match="ablation='nope'"):
        ablation.variants("nope")


LC = {"mean": 2.0}


def _results(rng, shift, verdict, dens=(1.0, 8.0, 16.0), setup="options"):
    dens = list(dens)
    idm = rng.uniform(0.8, 0.9, len(dens))
    per = idm + shift + rng.normal(0, 0.01, (10, len(dens)))
    return {
        "sweep": {
            "setups": [setup],
            "test_densities": dens,
            "train": {"traffic": "varied", "env": {"keep_right_rule": 1.0}},
        },
        "train_density_min": 3.0,
        "train_density_max": 8.0,
        "seeds": {
            "idm": {"reward_mean": idm.tolist()},
            setup: {"seeds": [_seed(p, k) for k, p in enumerate(per)]},
        },
        "tests": {s: {"overtaking": {"metrics": {"lane_changes": LC}}} for s in (setup, "idm")},
        "claims": [{"claim": "a claim", "verdict_paper": HOLDS, "verdict": verdict}],
    }, per - idm


def _seed(reward, k):
    """Seed k: reward by density, 4 lane changes of 5 s (k odd) or 6 s, RMS jerk 10 + k."""
    t = 5.0 + k % 2
    return {
        "density": {"reward_mean": reward.tolist()},
        "lane_changes": {"count": 4, "sum": 4 * t, "sumsq": 4 * t * t, "overshoot_max": 0.0},
        "overtaking": {"rms_jerk": 10.0 + k},
    }


def test_margins_are_the_per_seed_paired_means():
    data, diff = _results(np.random.default_rng(0), 0.02, HOLDS)
    m = ablation.margins(data)["options"]
    assert m["mean"] == pytest.approx(diff.mean())
    lo, hi = m["interval"]
    assert lo < m["mean"] < hi and hi - lo < 0.02  # ten seeds at sd 0.01 / sqrt(3)
    assert m["seeds_above_idm"] == [int(x) for x in (diff > 0).sum(axis=0)]
    assert m["by_density"][2]["mean"] == pytest.approx(diff[:, 2].mean())


def test_write_puts_each_variants_rows_side_by_side(tmp_path):
    rng = np.random.default_rng(1)
    for name, shift, verdict in (("ours", 0.02, HOLDS), ("plain", -0.02, INCONCLUSIVE)):
        (tmp_path / name).mkdir()
        data, _ = _results(rng, shift, verdict)
        (tmp_path / name / "results.json").write_text(json.dumps(data))
    res = ablation.write(tmp_path, "choices", "paper", Overrides(episodes=100))
    saved = json.loads((tmp_path / "results.json").read_text())
    assert saved == json.loads(json.dumps(res))
    assert [v["name"] for v in saved["variants"]] == ["ours", "plain"]
    assert saved["variants"][1]["claims"][0]["verdict"] == INCONCLUSIVE
    assert saved["variants"][0]["margin_over_idm"]["options"]["mean"] > 0
    assert saved["variants"][1]["margin_over_idm"]["options"]["mean"] < 0
    drv = saved["variants"][0]["driving"]["options"]
    assert drv["lane_change_time"] == {"mean": 5.5, "std": 0.5, "n": 40}  # 5 s and 6 s, 20 each
    assert drv["rms_jerk"]["mean"] == pytest.approx(14.5)
    report = (tmp_path / "report.md").read_text()
    assert f"| a claim | {HOLDS} / {HOLDS} | {HOLDS} / {INCONCLUSIVE} |" in report
    assert "optdrive ablate choices --budget paper --episodes 100" in report


def test_write_names_what_is_missing(tmp_path):
    with pytest.raises(ValueError, match="no variant of 'choices' has finished"):
        ablation.write(tmp_path, "choices", "paper", Overrides())
    (tmp_path / "ours").mkdir()
    (tmp_path / "ours" / "results.json").write_text("{}")
    with pytest.raises(ValueError, match="no per-seed tests; run `optdrive test-seeds"):
        ablation.write(tmp_path, "choices", "paper", Overrides())
    data, _ = _results(np.random.default_rng(2), 0.0, HOLDS)
    (tmp_path / "ours" / "results.json").write_text(json.dumps(data))
    res = ablation.write(tmp_path, "choices", "paper", Overrides())
    assert [v["name"] for v in res["variants"]] == ["ours"] and res["missing"] == ["plain"]
    assert "- **plain**: not found" in (tmp_path / "report.md").read_text()


def test_levers_train_flex_and_dense_traffic_and_test_beyond_it(tmp_path):
    base = Overrides(episodes=100)
    got = {v.name: ablation.variant_overrides(base, v) for v in ablation.variants("levers")}
    assert got["dense"].setups == ("hybrid",) and got["dense"].density_max == 16.0
    assert got["interrupt"].setups == ("flex",) and got["interrupt"].density_max is None
    assert got["flex_dense"].setups == ("flex",) and got["flex_dense"].density_max == 16.0
    assert all(max(o.test_densities) > 16.0 for k, o in got.items() if k != "hybrid")
    hybrid = ablation.variants("levers")[0]  # the baseline, read from choices/ours
    assert hybrid.source and hybrid.folder(tmp_path) == tmp_path / "../ablation_choices/ours"
    with pytest.raises(ValueError, match=r"only=\['nope'\]: not variants of 'levers'"):
        ablation.run("levers", tmp_path, "paper", base, only=("nope",))
    assert not any(tmp_path.iterdir())  # refused before anything was written


def test_variants_tested_at_other_densities_compare_over_the_common_ones(tmp_path):
    """levers: the baseline (hybrid, read from another folder, tested at 1-16) beside a
    variant of another setup tested at 24 too: margins over 1-16, '-' where not tested."""
    rng = np.random.default_rng(3)
    base, _ = _results(rng, 0.01, HOLDS, (1.0, 8.0, 16.0), "hybrid")
    flex, diff = _results(rng, 0.03, HOLDS, (1.0, 8.0, 16.0, 24.0), "flex")
    (tmp_path / "ablation_choices" / "ours").mkdir(parents=True)
    (tmp_path / "ablation_choices" / "ours" / "results.json").write_text(json.dumps(base))
    (tmp_path / "levers" / "interrupt").mkdir(parents=True)
    (tmp_path / "levers" / "interrupt" / "results.json").write_text(json.dumps(flex))
    res = ablation.write(tmp_path / "levers", "levers", "paper", Overrides(episodes=100))
    assert res["common_densities"] == [1.0, 8.0, 16.0]
    assert [v["name"] for v in res["variants"]] == ["hybrid", "interrupt"]
    assert res["missing"] == ["dense", "flex_dense", "cruise", "cruise_dense"]
    m = res["variants"][1]["margin_over_idm"]["flex"]
    assert m["mean"] == pytest.approx(diff[:, :3].mean())  # 24 left out of the mean
    assert m["by_density"][3]["mean"] == pytest.approx(diff[:, 3].mean())
    report = (tmp_path / "levers" / "report.md").read_text()
    hybrid_row = next(r for r in report.splitlines() if r.startswith("| hybrid | hybrid |"))
    assert hybrid_row.split(" | ")[5] == "-"  # at 24: not tested (columns: at 16, at 24)
    assert "| flex | interrupt | 3-8 |" in report
