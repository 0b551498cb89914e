"""The reproduction sweep: budgets, the concrete sweep spec and its units.

A sweep trains every setup with R seeds (split into seed groups: one training unit each),
selects each setup's best seed (paper §5), then tests the selected policies and the
IDM/MOBIL ego (one test unit each). `Sweep` is frozen and serialised to `sweep.json` in
the output folder: a resumed sweep must match it.
"""

from __future__ import annotations

import dataclasses
import json
from dataclasses import dataclass
from typing import Literal

from optdrive.agents.config import AgentConfig
from optdrive.agents.registry import PAPER_SETUPS, SETUPS
from optdrive.sim.config import EnvParams, SimConfig, sized_for
from optdrive.train.config import TrainConfig

IDM = "idm"


@dataclass(frozen=True)
class Sweep:
    """Everything that fixes a reproduction's results (executors and paths excluded)."""

    budget: str
    setups: tuple[str, ...]
    train: TrainConfig
    """Training protocol of every setup (its `setup` field is replaced per setup)."""
    seed_groups: int = 1
    """Training units per setup; group g trains seeds [g R / G, (g + 1) R / G)."""
    test_densities: tuple[float, ...] = (1.0, 3.0, 5.0, 8.0, 12.0, 16.0)
    """Traffic densities of the tests (vehicles / km / lane); training draws 3 to 8."""
    test_episodes: int = 10
    """Episodes E per density and on the overtaking benchmark."""
    test_steps: int = 5000
    """Steps per test episode at each density."""
    overtaking_steps: int = 400
    """Steps of the overtaking benchmark (0.1 s each)."""
    test_seed: int = 1
    """PRNG seed of the test episodes (the same episodes for every policy)."""
    gif_every: int = 2
    """The overtaking GIFs show every k-th step."""
    shipped: tuple[str, ...] = ()
    """Setups whose policies shipped with the package (optdrive/pretrained) are driven on
    the same tests beside this run's, one unit each; reported apart, never in the claims."""
    fast_test_compile: bool = False
    """Compile the tests' programs for compile speed (runtime.xla.COMPILE_SPEED) rather
    than run speed: where they run for seconds (the quick budget), compiling is most of a
    test unit's time."""

    def __post_init__(self):
        if not self.setups:
            raise ValueError("setups: at least one setup")
        for s in self.setups:
            if s not in SETUPS:
                raise ValueError(f"setups: {s!r} is not one of {SETUPS}")
        if len(set(self.setups)) != len(self.setups):
            raise ValueError(f"setups: {list(self.setups)} repeats a setup")
        for s in self.shipped:
            if s not in SETUPS:
                raise ValueError(f"shipped: {s!r} is not one of {SETUPS}")
        if not 1 <= self.seed_groups <= self.train.seeds:
            raise ValueError(
                f"seed_groups={self.seed_groups}: must be in [1, seeds={self.train.seeds}]"
            )
        if not self.test_densities or min(self.test_densities) < 0:
            raise ValueError(f"test_densities={self.test_densities}: need densities >= 0")
        for name in ("test_episodes", "test_steps", "overtaking_steps", "gif_every"):
            if getattr(self, name) < 1:
                raise ValueError(f"{name}={getattr(self, name)}: must be >= 1")

    @property
    def test_compiler_options(self) -> dict | None:
        """XLA's options for the tests' programs (None: XLA's defaults)."""
        from optdrive.runtime.xla import COMPILE_SPEED

        return dict(COMPILE_SPEED) if self.fast_test_compile else None

    # -- units ----------------------------------------------------------------------------
    def group_seeds(self, g: int) -> range:
        r, n = self.train.seeds, self.seed_groups
        return range(g * r // n, (g + 1) * r // n)

    def train_config(self, setup: str, g: int) -> TrainConfig:
        seeds = self.group_seeds(g)
        return self.train.replace(setup=setup, seeds=len(seeds), first_seed=seeds.start)

    def units(self) -> list[Unit]:
        out = [Unit("train", s, g) for s in self.setups for g in range(self.seed_groups)]
        out += [Unit("test", s) for s in (*self.setups, IDM)]
        return out + [Unit("shipped", s) for s in self.shipped]

    # -- serialisation --------------------------------------------------------------------
    def to_dict(self) -> dict:
        d = dataclasses.asdict(self)
        d["train"] = self.train.to_dict()
        return d

    @classmethod
    def from_dict(cls, d: dict) -> Sweep:
        d = dict(d)
        d["train"] = TrainConfig.from_dict(d["train"])
        d["setups"] = tuple(d["setups"])
        d["shipped"] = tuple(d.get("shipped", ()))  # sweeps from before shipped policies
        d["test_densities"] = tuple(float(x) for x in d["test_densities"])
        return cls(**d)

    def to_json(self) -> str:
        return json.dumps(self.to_dict(), indent=2, sort_keys=True)


@dataclass(frozen=True)
class Unit:
    """One piece of work: train seed group `group` of `setup`, test `setup` (or idm), or
    test the policy of `setup` shipped with the package."""

    kind: str  # "train" | "test" | "shipped"
    setup: str
    group: int = 0

    @property
    def name(self) -> str:
        if self.kind == "train":
            return f"train-{self.setup}-g{self.group}"
        return f"test-{self.setup}" if self.kind == "test" else f"test-shipped-{self.setup}"


# the quick budget: light traffic and the short-horizon hyperparameters of
# tests/train/test_learning.py (the paper's gamma 0.99 / tau 1e-3 need ~1e5 steps to move)
QUICK_AGENT = AgentConfig(
    gamma=0.95,
    tau=0.05,
    lr_critic=1e-3,
    lr_actor=1e-3,
    explore_decay_steps=10_000,
    eps_start=0.5,
    sigma_start=0.3,
)


def _quick() -> Sweep:
    train = TrainConfig(
        seeds=3,
        episodes=30,
        episode_steps=1000,
        warmup_steps=1000,
        buffer_size=30_000,
        eval_every=5,
        eval_episodes=8,
        eval_steps=500,
        checkpoint_every=5,
        sim=SimConfig(n_vehicles=20),
        env=EnvParams(density_min=2.0, density_max=3.0),
        agent=QUICK_AGENT,
    )
    return Sweep(
        budget="quick",
        setups=PAPER_SETUPS,
        train=train,
        test_densities=(1.0, 2.0, 3.0, 5.0, 8.0),
        test_episodes=10,
        test_steps=600,
        shipped=shipped_setups(PAPER_SETUPS),
        fast_test_compile=True,
    )


def shipped_setups(setups) -> tuple[str, ...]:
    """Those of `setups` with a policy shipped in the package, then the shipped ones beyond
    the paper's four (cruise): a run shows them beside its own without training them."""
    from optdrive.train.pretrained import available

    have = available()
    ours = tuple(s for s in SETUPS if s not in PAPER_SETUPS and s not in setups)
    return tuple(s for s in (*setups, *ours) if s in have)


def _paper() -> Sweep:
    # two 5-seed groups per setup: eight units keep both cores of a 2-core machine busy to
    # the end (the slowest setup's two groups run side by side last), and each unit is half
    # as long to lose to a stop; per seed-step a 5-seed program runs as fast as a 10-seed
    # one (docs/results/README.md, `paper/`)
    return Sweep(
        budget="paper", setups=PAPER_SETUPS, train=TrainConfig(), test_steps=5000, seed_groups=2
    )


def _tiny() -> Sweep:
    """A smoke test of the whole pipeline (about 6 minutes on 2 cores, nearly all of it
    compilation; it learns nothing): the quick budget's traffic, tiny sizes and the
    paper's agent with small batches."""
    train = _quick().train.replace(
        seeds=2,
        episodes=3,
        episode_steps=40,
        warmup_steps=40,
        buffer_size=400,
        eval_every=1,
        eval_episodes=2,
        eval_steps=20,
        checkpoint_every=1,
        agent=AgentConfig(batch_size=16),
    )
    return Sweep(
        budget="tiny",
        setups=PAPER_SETUPS,
        train=train,
        test_densities=(1.0, 5.0),
        test_episodes=2,
        test_steps=30,
        overtaking_steps=30,
        gif_every=5,
    )


BUDGETS = {"tiny": _tiny, "quick": _quick, "paper": _paper}


def budget_sweep(name: str) -> Sweep:
    if name not in BUDGETS:
        raise ValueError(f"budget={name!r}: must be one of {sorted(BUDGETS)}")
    return BUDGETS[name]()


@dataclass(frozen=True)
class Overrides:
    """Fields of a budget to change (None: the budget's value); `optdrive reproduce` flags."""

    setups: tuple[Literal[SETUPS], ...] | None = None
    """Setups to train and test (default: the paper's four; flex and cruise are ours,
    beyond the paper)."""
    seeds: int | None = None
    """Seeds R per setup (default: the budget's)."""
    seed_groups: int | None = None
    """Training units per setup, each a group of seeds (default 1: all seeds vmapped)."""
    episodes: int | None = None
    """Training episodes per seed (default: the budget's)."""
    episode_steps: int | None = None
    """Steps T per training episode (default: the budget's)."""
    eval_every: int | None = None
    """Evaluate every this many episodes (default: the budget's)."""
    traffic: str | None = None
    """Traffic mix of training and of the tests (every policy, IDM/MOBIL included, meets
    the same): one of optdrive.sim.config.TRAFFIC_MIXES (default: the budget's)."""
    test_steps: int | None = None
    """Steps per test episode at each density (default: the budget's)."""
    test_episodes: int | None = None
    """Test episodes per density and on the overtaking benchmark (default 10)."""
    test_densities: tuple[float, ...] | None = None
    """Test densities in vehicles / km / lane (default: the budget's)."""
    shipped: bool | None = None
    """Also drive the package's shipped policies of these setups on the same tests, reported
    apart (default: yes at the quick budget, no at the others)."""
    keep_right_rule: float | None = None
    """Shape of the reward's keep-right penalty in training and every test (IDM/MOBIL
    scored alike): 0 from the position alone, 1 "keep right unless overtaking"
    (EnvParams.keep_right_rule; default: the budget's)."""
    density_min: float | None = None
    """Lowest traffic density of training, vehicles / km / lane (EnvParams.density_min;
    default: the budget's, 3 at the paper budget); the claims' "training range" follows."""
    density_max: float | None = None
    """Highest traffic density of training (EnvParams.density_max; default: the budget's,
    8 at the paper budget)."""

    def apply(self, sweep: Sweep) -> Sweep:
        given = {k: v for k, v in dataclasses.asdict(self).items() if v is not None}
        train = {k: given.pop(k) for k in TRAIN_FIELDS if k in given}
        env = {k: given.pop(k) for k in ENV_FIELDS if k in given}
        if env:
            train["env"] = sweep.train.env.replace(**env)
        if "density_max" in env:  # arrays large enough for the densest training traffic
            train["sim"] = sized_for(sweep.train.sim, [env["density_max"]])
        setups = given.get("setups", sweep.setups)
        if "shipped" in given:
            given["shipped"] = shipped_setups(setups) if given["shipped"] else ()
        else:  # the paper's setups left out are not tested shipped either
            keep = [s for s in sweep.shipped if s in setups or s not in PAPER_SETUPS]
            given["shipped"] = tuple(keep)
        return dataclasses.replace(sweep, train=sweep.train.replace(**train), **given)


TRAIN_FIELDS = ("seeds", "episodes", "episode_steps", "eval_every", "traffic")  # Sweep.train
ENV_FIELDS = ("keep_right_rule", "density_min", "density_max")  # Sweep.train.env
