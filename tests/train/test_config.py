"""TrainConfig holds a SimConfig and an EnvParams (no copies of their fields); configs
written before that (flat road, n_vehicles, density_min, density_max) read as the same."""

import json
from pathlib import Path

import pytest

from optdrive.experiments.config import Sweep, budget_sweep
from optdrive.sim.config import TRAFFIC_MIXES, EnvParams, SimConfig
from optdrive.train import TrainConfig
from optdrive.train.config import LEGACY_FIELDS

ROOT = Path(__file__).resolve().parents[2]
STORED = sorted((ROOT / "docs" / "results").glob("*/train/*/config.json")) + sorted(
    (ROOT / "src" / "optdrive" / "pretrained").glob("*/config.json")
)


def test_defaults_are_the_simulators_and_round_trip():
    c = TrainConfig()
    assert c.sim == SimConfig() and c.env == EnvParams()
    assert TrainConfig.from_dict(json.loads(c.to_json())) == c
    d = c.to_dict()
    assert not set(LEGACY_FIELDS) & set(d)  # no copies at the top level
    assert d["sim"]["road"] == "circuit" and d["env"]["density_max"] == 8.0


def test_env_params_apply_the_mix_and_the_episode_length():
    c = budget_sweep("quick").train
    p = c.env_params()
    assert (p.density_min, p.density_max, p.max_steps) == (2.0, 3.0, c.episode_steps)
    for k, v in TRAFFIC_MIXES[c.traffic].items():
        assert getattr(p, k) == v
    assert hash(c) == hash(budget_sweep("quick").train)  # make_train's cache key


def test_a_flat_config_reads_as_the_composed_one():
    new = budget_sweep("quick").train
    flat = new.to_dict()
    sim, env = flat.pop("sim"), flat.pop("env")
    flat |= {"road": sim["road"], "n_vehicles": sim["n_vehicles"]}
    flat |= {"density_min": env["density_min"], "density_max": env["density_max"]}
    # written before the keep-right rule too: its reward was the position-only p_R
    assert TrainConfig.from_dict(flat) == new.replace(env=new.env.replace(keep_right_rule=0.0))
    with pytest.raises(ValueError, match=r"sim: unknown fields \['colour'\]"):
        TrainConfig.from_dict({"sim": {"colour": 1}})
    with pytest.raises(ValueError, match=r"config: unknown fields \['speed'\]"):
        TrainConfig.from_dict({"speed": 1})


@pytest.mark.parametrize("path", STORED, ids=lambda p: str(p.relative_to(ROOT)))
def test_every_stored_config_loads_and_keeps_its_values(path):
    """The archived runs' and the shipped policies' config.json (written flat) load, and
    the fields they name keep their values."""
    d = json.loads(path.read_text())
    c = TrainConfig.from_dict(d)
    for k, part in LEGACY_FIELDS.items():
        if k in d:
            assert getattr(getattr(c, part), k) == d[k]
    assert c.setup == d["setup"] and c.episode_steps == d["episode_steps"]
    assert TrainConfig.from_dict(json.loads(c.to_json())) == c


def test_the_stored_sweeps_load():
    for path in sorted((ROOT / "docs" / "results").glob("*/sweep.json")):
        d = json.loads(path.read_text())["train"]
        sw = Sweep.from_dict(json.loads(path.read_text()))
        assert sw.train.sim.road == d.get("road", d.get("sim", {}).get("road"))


def test_a_config_without_the_keep_right_rule_trained_under_the_position_only_p_r():
    c = TrainConfig()
    assert c.env.keep_right_rule == 1.0  # today's default: keep right unless overtaking
    d = c.to_dict()
    del d["env"]["keep_right_rule"]
    assert TrainConfig.from_dict(d).env.keep_right_rule == 0.0
    assert TrainConfig.from_dict(c.to_dict()) == c
    for path in STORED:  # the archived runs and shipped policies, before the rule or after
        d = json.loads(path.read_text())
        want = d.get("env", {}).get("keep_right_rule", 0.0)
        assert TrainConfig.from_dict(d).env.keep_right_rule == want
    assert any("keep_right_rule" not in json.loads(p.read_text()).get("env", {}) for p in STORED)
