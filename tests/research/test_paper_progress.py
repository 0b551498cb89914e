"""research.paper_progress on the paper run's archive (reads files only)."""

import json

from research import RESULTS
from research.paper_progress import main


def test_one_row_per_finished_training_unit_of_the_archive(capsys):
    units = sorted((RESULTS / "paper" / "units").glob("train-*.json"))
    lines = main([str(RESULTS / "paper")])
    assert capsys.readouterr().out.splitlines() == lines
    assert len(lines) == 2 + len(units) and len(units) == 8
    for line, path in zip(lines[2:], units, strict=True):
        unit = json.loads(path.read_text())
        cells = [c.strip() for c in line.strip("|").split("|")]
        assert cells[0] == unit["unit"]
        assert cells[1].startswith(f"{unit['unit_wall_s']:.0f} / ")
        assert len(cells[3].split(" / ")) == unit["summary"]["seeds"]  # a score per seed
        assert cells[-1].startswith(f"{unit['commit']}, ")
