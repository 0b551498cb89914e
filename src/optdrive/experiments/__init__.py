"""The paper's protocol as one sweep: train every setup, select, test, report.

from optdrive.experiments import budget_sweep, reproduce
reproduce(budget_sweep("quick"), "runs/quick")          # or executor="ray"
"""

from optdrive.experiments.config import BUDGETS, IDM, Overrides, Sweep, Unit, budget_sweep
from optdrive.experiments.sweep import reproduce, run_units
from optdrive.experiments.units import sweep_test_keys

__all__ = [
    "BUDGETS",
    "IDM",
    "Overrides",
    "Sweep",
    "Unit",
    "budget_sweep",
    "reproduce",
    "run_units",
    "sweep_test_keys",
]
