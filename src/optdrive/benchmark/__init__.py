"""The benchmark: `optdrive score`, a versioned task suite and reference scorecards.

    from optdrive import benchmark
    result = benchmark.score("hybrid", "smoke")            # a shipped policy
    result = benchmark.score(my_fn, "full", mode="options") # a batched NumPy callable
    result = benchmark.score(benchmark.from_policy(policy, params), "smoke")  # a JAX policy
    print(benchmark.table(result))

suite.py (the tasks, SUITE_VERSION), agents.py (what can be scored and the callable's
signature), drive.py (the compiled and the vector-env paths), scoring.py (the figures and
their intervals), reference.py (the shipped scorecards), report.py (table, figure).
"""

from optdrive.benchmark.agents import (
    Agent,
    from_callable,
    from_policy,
    from_run,
    from_sb3,
    policy_callable,
)
from optdrive.benchmark.reference import load_reference, write_reference
from optdrive.benchmark.report import figure, table
from optdrive.benchmark.scoring import score
from optdrive.benchmark.suite import SUITE_VERSION, SUITES, Task, get_suite

__all__ = [
    "SUITES",
    "SUITE_VERSION",
    "Agent",
    "Task",
    "figure",
    "from_callable",
    "from_policy",
    "from_run",
    "from_sb3",
    "get_suite",
    "load_reference",
    "policy_callable",
    "score",
    "table",
    "write_reference",
]
