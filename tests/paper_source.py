"""Where the paper's LaTeX source lies beside a checkout (shared/, one level up or in it)."""

from pathlib import Path


def paper_tex() -> Path | None:
    """The paper's .tex, or None where this checkout has no shared/ beside it."""
    here = Path(__file__).resolve().parents[1]
    for root in (here, here.parent):
        tex = root / "shared" / "paper" / "hybrid-options.tex"
        if tex.exists():
            return tex
    return None
