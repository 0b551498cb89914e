"""The benchmark's task suites: the paper's tests as named tasks with fixed episodes.

A task is everything that fixes its episodes: the simulator (SimConfig: road, scenario,
array size), the traffic and reward (EnvParams, max_steps = the episode length), the
number of episodes E, their length T (steps of 0.1 s) and the seed of their keys. Its
episodes are those of `rollout.rollouts(he, policy, PRNGKey(seed), T, E)`: episode e
starts from `rollout.reset_keys(PRNGKey(seed), E)[e]`, whichever way it is driven (a
compiled JAX policy or a NumPy callable on the vector env), and ends at T steps or at the
ego's first collision. Every driver meets the same initial states.

Suites (SUITES):
  full   the paper's tests and the traffic it does not train on, 10 episodes each:
           overtaking     the overtaking benchmark (paper §5): 400 steps
           cut_in         a vehicle steers into the ego's lane 35 m ahead: 150 steps
           density_X      random traffic at X = 1, 3, 5, 8, 12, 16 vehicles / km / lane (the
                          paper's test densities) and 24 (beyond them): 5000 steps, the
                          paper's test length; the same episode keys at every density
           hwsim          random traffic on hwsim's circuit (the paper's simulator's road),
                          the training density range (3-8 / km / lane): 2000 steps
           traffic_M      random traffic of mix M (sim.config.TRAFFIC_MIXES: mixed, idm,
                          rule, fast, spread, lorry) at the training densities: 2000 steps
  smoke  three tasks of 2 short episodes (overtaking, density_16, traffic_lorry) for CI.

Traffic of the paper's tests (overtaking, cut_in, density_X, hwsim): TEST_TRAFFIC, the
mix the shipped drivers trained on ('varied'), as `optdrive reproduce` tests them.

SUITE_VERSION names the suite's definition: it is written into every score and reference
scorecard, and changes with any task (the shipped scorecards record `fingerprint`, a hash
of every task's fields, which the tests compare with the suites here).
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
from dataclasses import dataclass

from optdrive.sim.config import (
    EnvParams,
    SimConfig,
    fixed_density,
    sized_for,
    traffic_mix,
    validate_params,
)

SUITE_VERSION = "1.0"
"""The suites' version: bump it with any change to a task (and rewrite the scorecards)."""

PAPER_DENSITIES = (1.0, 3.0, 5.0, 8.0, 12.0, 16.0)
"""The paper's test densities (vehicles / km / lane); training draws 3 to 8."""
BEYOND_DENSITY = 24.0
"""A test density beyond the paper's (vehicles / km / lane)."""
TEST_TRAFFIC = "varied"
"""Traffic mix of the paper's tests: the shipped drivers' training traffic."""
MIXES = ("mixed", "idm", "rule", "fast", "spread", "lorry")
"""The traffic mixes scored as tasks of their own (sim.config.TRAFFIC_MIXES)."""


@dataclass(frozen=True)
class Task:
    """One benchmark task: E episodes of T steps on (config, params) from PRNGKey(seed).

    params.max_steps is T: an episode is truncated at T steps unless the ego collides."""

    name: str
    description: str
    config: SimConfig
    params: EnvParams
    episodes: int
    steps: int
    seed: int

    def __post_init__(self):
        for what in ("episodes", "steps"):
            if getattr(self, what) < 1:
                raise ValueError(f"task {self.name}: {what}={getattr(self, what)} must be >= 1")
        if int(self.params.max_steps) != self.steps:
            raise ValueError(f"task {self.name}: params.max_steps must equal steps={self.steps}")
        validate_params(self.config, self.params)

    @property
    def gym_id(self) -> str:
        """Its Gymnasium id, e.g. optdrive/Overtaking-v0 (runtime.registration)."""
        return gym_id(self.name)

    def to_dict(self) -> dict:
        """Every field, JSON-able (what `fingerprint` hashes)."""
        return {
            "name": self.name,
            "config": dataclasses.asdict(self.config),
            "params": {f.name: float(getattr(self.params, f.name)) for f in _fields()},
            "episodes": self.episodes,
            "steps": self.steps,
            "seed": self.seed,
        }


def _fields():
    return dataclasses.fields(EnvParams)


def gym_id(name: str) -> str:
    """The Gymnasium id of task `name`: its words capitalised, e.g. cut_in -> CutIn,
    density_24 -> Density24, traffic_lorry -> TrafficLorry."""
    return "optdrive/" + "".join(w.capitalize() for w in name.split("_")) + "-v0"


def _params(mix: str, steps: int) -> EnvParams:
    return traffic_mix(EnvParams(), mix).replace(max_steps=steps)


def _full() -> tuple[Task, ...]:
    base = SimConfig()
    dense = sized_for(base, (*PAPER_DENSITIES, BEYOND_DENSITY))
    tasks = [
        Task(
            "overtaking",
            "the overtaking benchmark: one slow vehicle 80 m ahead in the ego's lane",
            dataclasses.replace(base, scenario="overtaking"),
            _params(TEST_TRAFFIC, 400),
            10,
            400,
            0,
        ),
        Task(
            "cut_in",
            "a vehicle 35 m ahead in the next lane steers into the ego's lane",
            SimConfig(scenario="cut_in", n_vehicles=2),
            _params(TEST_TRAFFIC, 150),
            10,
            150,
            0,
        ),
    ]
    for x in (*PAPER_DENSITIES, BEYOND_DENSITY):
        tasks.append(
            Task(
                f"density_{x:g}",
                f"random traffic at {x:g} vehicles / km / lane",
                dense,
                fixed_density(_params(TEST_TRAFFIC, 5000), x),
                10,
                5000,
                1,
            )
        )
    tasks.append(
        Task(
            "hwsim",
            "random traffic on hwsim's circuit, 3-8 vehicles / km / lane",
            dataclasses.replace(base, road="hwsim"),
            _params(TEST_TRAFFIC, 2000),
            10,
            2000,
            3,
        )
    )
    for m in MIXES:
        tasks.append(
            Task(
                f"traffic_{m}",
                f"random traffic of the '{m}' mix, 3-8 vehicles / km / lane",
                base,
                _params(m, 2000),
                10,
                2000,
                2,
            )
        )
    return tuple(tasks)


def _smoke() -> tuple[Task, ...]:
    base = SimConfig()
    dense = sized_for(base, (16.0,))
    return (
        Task(
            "overtaking",
            "the overtaking benchmark, 2 short episodes",
            dataclasses.replace(base, scenario="overtaking"),
            _params(TEST_TRAFFIC, 200),
            2,
            200,
            0,
        ),
        Task(
            "density_16",
            "random traffic at 16 vehicles / km / lane, 2 short episodes",
            dense,
            fixed_density(_params(TEST_TRAFFIC, 200), 16.0),
            2,
            200,
            1,
        ),
        Task(
            "traffic_lorry",
            "random traffic with lorries, 2 short episodes",
            dense,
            _params("lorry", 200),
            2,
            200,
            2,
        ),
    )


SUITES: dict[str, tuple[Task, ...]] = {"smoke": _smoke(), "full": _full()}
"""The suites by name."""


def get_suite(name: str) -> tuple[Task, ...]:
    """The tasks of suite `name`; a ValueError names the suites otherwise."""
    if name not in SUITES:
        raise ValueError(f"suite={name!r}: must be one of {sorted(SUITES)}")
    return SUITES[name]


def select(tasks: tuple[Task, ...], names) -> tuple[Task, ...]:
    """The tasks named in `names` (in the suite's order); all for an empty `names`. A
    ValueError names an unknown one and the choices."""
    if not names:
        return tasks
    have = [t.name for t in tasks]
    for n in names:
        if n not in have:
            raise ValueError(f"task={n!r}: not in this suite; its tasks are {have}")
    return tuple(t for t in tasks if t.name in names)


def fingerprint(tasks) -> str:
    """A hash (12 hex digits) of SUITE_VERSION and every field of `tasks`."""
    text = json.dumps([SUITE_VERSION, [t.to_dict() for t in tasks]], sort_keys=True)
    return hashlib.sha256(text.encode()).hexdigest()[:12]


def groups(tasks) -> list[tuple[Task, ...]]:
    """`tasks` grouped by (config, episodes, steps), in order of first appearance: the
    tasks of one group run as one compiled program (vmapped over their params and keys)."""
    out: dict = {}
    for t in tasks:
        out.setdefault((t.config, t.episodes, t.steps), []).append(t)
    return [tuple(g) for g in out.values()]


def gym_task(name: str) -> Task:
    """The task of the full suite behind a registered Gymnasium id."""
    for t in SUITES["full"]:
        if t.name == name:
            return t
    raise ValueError(f"task={name!r}: not a task of the full suite")


__all__ = [
    "BEYOND_DENSITY",
    "MIXES",
    "PAPER_DENSITIES",
    "SUITES",
    "SUITE_VERSION",
    "TEST_TRAFFIC",
    "Task",
    "fingerprint",
    "get_suite",
    "groups",
    "gym_id",
    "select",
]
