"""Ship a finished reproduction's selected policies with the package.

    optdrive export-pretrained --sweep runs/paper --into-package   # -> optdrive/pretrained/
    optdrive export-pretrained --sweep runs/paper --dest DIR       # -> DIR/<setup>/

For every setup of the sweep: the seed and evaluation the paper's selection rule picked
(`units.select`, the one its tests used) become `optdrive/pretrained/<setup>/` (see
`optdrive.train.pretrained`), with the sweep's budget, the commit its training ran at and
the scores recorded with the exported parameters.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from optdrive.experiments.provenance import code_commit
from optdrive.experiments.units import Unit, finished, load_sweep, selected_run
from optdrive.train.pretrained import PRETRAINED_DIR, export


def check_dest(dest: Path | None, into_package: bool) -> Path:
    """The folder to export to: `dest`, or the package's own with into_package (the
    policies every user of this install gets: replaced only when asked for by name)."""
    if into_package:
        if dest is not None and Path(dest).resolve() != PRETRAINED_DIR.resolve():
            raise ValueError(f"dest={dest}: --into-package writes {PRETRAINED_DIR}; give one")
        return PRETRAINED_DIR
    if dest is None:
        raise ValueError(
            "dest: give --dest DIR, or --into-package to replace the policies shipped in "
            f"{PRETRAINED_DIR}"
        )
    if Path(dest).resolve() == PRETRAINED_DIR.resolve():
        raise ValueError(
            f"dest={dest}: the package's shipped policies; add --into-package to replace them"
        )
    return Path(dest)


def export_sweep(
    out: Path, dest: Path | None = None, setups=None, into_package: bool = False
) -> dict:
    """Export the selected policy of each of `setups` (default: all the sweep's) from the
    finished sweep in `out` to `dest`/<setup> (into_package: the package's own folder,
    which is refused otherwise). Returns {setup: meta}."""
    out, dest = Path(out), check_dest(dest, into_package)
    sw = load_sweep(out)
    setups = list(setups or sw.setups)
    unknown = [s for s in setups if s not in sw.setups]
    if unknown:
        raise ValueError(f"setups={unknown}: not in the sweep's {list(sw.setups)}")
    metas = {}
    # once, before writing: each export changes the package's tracked files
    exported_at = code_commit()
    for s in setups:
        units = [Unit("train", s, g) for g in range(sw.seed_groups)]
        missing = [u.name for u in units if finished(out, u) is None]
        if missing:
            raise ValueError(f"sweep={out}: training units {missing} are not finished")
        sel, run, local = selected_run(out, sw, s)
        source = {
            "sweep": out.name,
            "budget": sw.budget,
            "selected": sel,
            "trained_at_commit": finished(out, units[sel["group"]]).get("commit"),
            "exported_at_commit": exported_at,
        }
        metas[s] = export(run, local, dest / s, source)
    return metas


@dataclass
class ExportPretrained:
    """Ship a finished reproduction's selected policies with the package."""

    sweep: Path
    """A finished `optdrive reproduce` output folder."""
    dest: Path | None = None
    """Where the policies go (DEST/<setup>/); or --into-package."""
    into_package: bool = False
    """Replace the policies shipped in the package's own folder (optdrive/pretrained/)."""
    setups: tuple[str, ...] = ()
    """Setups to export (default: all the sweep's)."""


def main(cmd: ExportPretrained) -> dict:
    metas = export_sweep(cmd.sweep, cmd.dest, cmd.setups or None, cmd.into_package)
    for s, m in metas.items():
        sc = m["scores"]
        print(
            f"{s}: seed {m['seed']}, episode {m['source']['selected']['episode']}; "
            f"overtaking {sc['overtaking']['reward_mean']:.3f}, "
            f"training traffic {sc['training_traffic']['reward_mean']:.3f}"
        )
    return metas
