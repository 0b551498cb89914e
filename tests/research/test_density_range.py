"""research.density_range on a shipped policy, at a tiny budget."""

import json

import numpy as np
import pytest

from optdrive.train.pretrained import PRETRAINED_DIR, meta
from research.density_range import KEYS, main


@pytest.mark.slow  # compiles the learned and the IDM/MOBIL drivers' rollouts
def test_the_shipped_options_policy_and_idm_at_one_density(tmp_path, capsys):
    out = tmp_path / "out.json"
    spec = f"shipped={PRETRAINED_DIR / 'options'}"
    res = main([str(out), spec, "--densities", "12", "--episodes", "1", "--steps", "30"])
    assert json.loads(out.read_text()) == res
    assert res["densities"] == [12.0] and (res["episodes"], res["steps"]) == (1, 30)
    r = res["runs"]["shipped"]
    assert r["seeds"] == [0] and len(r["seeds"]) == 1
    assert meta("options")  # the shipped run: one seed
    for who in (r, res["idm"]):
        vals = {k: np.asarray(who[k], np.float64) for k in KEYS}
        assert vals["reward_mean"].shape[-1] == 1
        assert ((vals["reward_mean"] > -1.0) & (vals["reward_mean"] <= 1.0)).all()
        assert ((vals["right_lane_share"] >= 0) & (vals["right_lane_share"] <= 1)).all()
        assert (vals["speed_mean"] > 0).all() and (vals["lane_changes"] >= 0).all()
    printed = capsys.readouterr().out
    assert "12 vehicles / km / lane" in printed and "shipped seed 0" in printed
