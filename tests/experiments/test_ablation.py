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


def _results(rng, shift, verdict):
    dens = [1.0, 8.0, 16.0]
    idm = rng.uniform(0.8, 0.9, len(dens))
    per = idm + shift + rng.normal(0, 0.01, (10, len(dens)))
    return {
        "sweep": {
            "setups": ["options"],
            "test_densities": dens,
            "train": {"traffic": "varied", "env": {"keep_right_rule": 1.0}},
        },
        "seeds": {
            "idm": {"reward_mean": idm.tolist()},
            "options": {"seeds": [{"density": {"reward_mean": p.tolist()}} for p in per]},
        },
        "tests": {s: {"overtaking": {"metrics": {"lane_changes": LC}}} for s in ("options", "idm")},
        "claims": [{"claim": "a claim", "verdict_paper": HOLDS, "verdict": verdict}],
    }, per - idm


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
    assert "- **plain**: not run yet" in (tmp_path / "report.md").read_text()


def test_levers_train_flex_and_dense_traffic_and_test_beyond_it(tmp_path):
    base = Overrides(episodes=100)
    got = {v.name: ablation.variant_overrides(base, v) for v in ablation.variants("levers")}
    assert got["dense"].setups == ("hybrid",) and got["dense"].density_max == 16.0
    assert got["interrupt"].setups == ("flex",) and got["interrupt"].density_max is None
    assert got["flex_dense"].setups == ("flex",) and got["flex_dense"].density_max == 16.0
    assert all(max(o.test_densities) > 16.0 for o in got.values())  # a density never trained
    with pytest.raises(ValueError, match=r"only=\['nope'\]: not variants of 'levers'"):
        ablation.run("levers", tmp_path, "paper", base, only=("nope",))
    assert not any(tmp_path.iterdir())  # refused before anything was written
