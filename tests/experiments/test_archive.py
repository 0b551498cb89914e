"""What an archive keeps for `optdrive test-seeds`: each seed's own pick (synthetic run
folder, no JAX program)."""

from optdrive.experiments import seeds as S
from tests.experiments.test_seeds import _run_folder


def test_an_archive_keeps_each_seeds_own_pick(tmp_path):
    from optdrive.experiments.archive import archive_sweep

    out, _ = _run_folder(tmp_path, kept=range(7))
    (out / "seeds").mkdir()
    (out / "seeds" / "options.json").write_text("{}")
    archive_sweep(out, tmp_path / "arc")
    params = tmp_path / "arc" / "train" / "options-g0" / "params"
    assert sorted(p.name for p in params.iterdir()) == ["ep0004.npz", "ep0005.npz"]
    assert (tmp_path / "arc" / "train" / "options-g0" / "final.npz").exists()
    assert (tmp_path / "arc" / "seeds" / "options.json").exists()
    # so every seed of the archive is tested at its own pick
    from optdrive.experiments.units import load_sweep

    arc = tmp_path / "arc"
    assert all(c["own"] for c in S.seed_choices(arc, load_sweep(arc), "options"))
