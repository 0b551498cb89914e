"""The report's figures: what each draws, read back from the artists."""

import matplotlib

matplotlib.use("Agg")

from optdrive.viz import plots  # noqa: E402


def _density(lo, hi):
    return {
        "densities": [1.0, 5.0, 12.0],
        "lane_change_time": {"mean": [lo, lo, lo], "min": [lo, lo, lo], "max": [hi, hi, hi]},
        "reward_mean": {"mean": [0.9, 0.8, 0.7], "min": [0.9, 0.8, 0.7], "max": [0.9, 0.8, 0.7]},
    }


def test_every_density_panel_marks_the_training_range_and_a_panel_can_keep_to_some_policies(
    tmp_path, monkeypatch
):
    spans = []
    real = matplotlib.axes.Axes.axvspan
    monkeypatch.setattr(
        matplotlib.axes.Axes,
        "axvspan",
        lambda ax, *a, **k: spans.append((ax, a)) or real(ax, *a, **k),
    )
    data = {"continuous": _density(3.0, 368.0), "options": _density(4.5, 5.0)}
    metrics = {
        "reward_mean": "reward",
        "lane_change_time": "lane-change time (s)",
        "options_only": ("lane_change_time", "option setups", ["options"]),
    }
    drawn = plots.against_density(data, metrics, tmp_path / "d.png", train_range=(3.0, 8.0))
    assert (tmp_path / "d.png").read_bytes()[:4] == b"\x89PNG"
    assert len(spans) == 3 and all(a == (3.0, 8.0) for _, a in spans)  # one per panel
    assert set(drawn["lane_change_time"]) == {"continuous", "options"}
    assert set(drawn["options_only"]) == {"options"}  # its own scale: continuous left out
    spans.clear()
    plots.against_density(data, metrics, tmp_path / "e.png")
    assert spans == []  # no range given, none drawn


def test_slot_bars_keep_each_slot_apart(tmp_path):
    values = {
        "combined": {
            "longitudinal": {"maintain": 0.3, "vel_up": 0.5},
            "lateral": {"maintain": 0.9},
        },
        "hybrid": {"lateral": {"maintain": 0.4}},
    }
    drawn = plots.slot_bars(values, tmp_path / "a.png", "share")
    assert drawn == {
        "longitudinal": {"combined": {"maintain": 0.3, "vel_up": 0.5}},
        "lateral": {"combined": {"maintain": 0.9}, "hybrid": {"maintain": 0.4}},
    }
    assert (tmp_path / "a.png").read_bytes()[:4] == b"\x89PNG"
