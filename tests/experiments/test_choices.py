"""The choices the paper leaves open: every record complete, quoted from the paper, and
shown with the run's own value."""

import json
from pathlib import Path

import pytest

from optdrive.experiments import choices as CH
from tests.paper_source import paper_tex

QUICK = Path(__file__).parents[2] / "docs" / "results" / "quick" / "results.json"


def test_every_choice_has_all_five_fields_and_says_when_it_was_decided():
    rows = CH.choices(json.loads(QUICK.read_text()))
    assert len(rows) == len(CH.CHOICES) >= 8
    for r in rows:
        assert set(r) >= {"name", "paper", "ours", "why", "decided"}, r
        assert all(isinstance(r[k], str) and r[k].strip() for k in CH.FIELDS), r
        assert r["decided"] in {"before", "after"}, r
        assert "{v}" not in r["ours"]
    names = {r["name"] for r in rows}
    for need in ("training traffic density", "test densities", "traffic mix"):
        assert need in names
    after = {r["name"] for r in rows if r["decided"] == "after"}
    assert {"traffic mix", "keep-right penalty"} <= after  # chosen to make options overtake


@pytest.mark.skipif(paper_tex() is None, reason="the paper's LaTeX source is not here")
def test_the_paper_column_quotes_the_paper_or_says_silent():
    tex = " ".join(paper_tex().read_text().split())
    for c in CH.CHOICES:
        if not c.paper.startswith("silent"):
            for part in c.paper.split(" [...] "):
                assert part in tex, (c.name, part)


def test_ours_is_the_run_s_own_value_and_says_where_it_is_not_the_paper_budget_s():
    data = json.loads(QUICK.read_text())
    rows = {r["name"]: r for r in CH.choices(data)}
    lo, hi = (data["sweep"]["train"]["env"][f"density_{e}"] for e in ("min", "max"))
    assert rows["training traffic density"]["ours"].startswith(f"{lo:g} to {hi:g} ")
    assert "the paper budget: 3 to 8" in rows["training traffic density"]["ours"]
    data["sweep"]["train"]["env"]["keep_right_rule"] = 0.0
    assert (
        "keep_right_rule = 0 "
        in {r["name"]: r for r in CH.choices(data)}["keep-right penalty"]["ours"]
    )
    del data["sweep"]["train"]["traffic"]  # not recorded: the paper budget's, and said
    ours = {r["name"]: r for r in CH.choices(data)}["traffic mix"]["ours"]
    assert ours.startswith("'varied'") and "not recorded in this run" in ours
    paper = {r["name"]: r for r in CH.choices({"budget": "paper", "sweep": _paper_sweep()})}
    assert not any("paper budget" in r["ours"] for r in paper.values())
    assert "1442 m" in paper["road"]["ours"] and "2e5" in paper["exploration schedule"]["ours"]


def _paper_sweep():
    from optdrive.experiments.config import budget_sweep

    return budget_sweep("paper").to_dict()
