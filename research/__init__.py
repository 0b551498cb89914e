"""Investigations of optdrive: measurements behind docs/results, not part of the package.

Run from the repository root as `python -m research.NAME ...` (each module's docstring
gives its command); nothing here is installed. These modules import only optdrive's
public API (module-level names without a leading underscore), never patch it, and
write their results under docs/results (RESULTS) unless told otherwise. optdrive never
imports them (an import-linter contract in pyproject.toml); tests/research runs each at
a tiny budget.
"""

from pathlib import Path

RESULTS = Path(__file__).resolve().parent.parent / "docs" / "results"
"""docs/results of this checkout: where the investigations' results are kept."""
