"""The training configuration: typed, documented (the docstrings are the CLI help), checked.

Defaults are the paper's protocol (§5, Table 2): 10 seeds, 300 episodes of T = 5000
steps, a 6400-step warm-up, a 1e6 replay buffer per seed; learner hyperparameters live
in `agent` (`optdrive.agents.config.AgentConfig`).
"""

from __future__ import annotations

import dataclasses
import json
from dataclasses import dataclass, field
from typing import Literal

from optdrive.agents.config import AgentConfig
from optdrive.agents.registry import SETUPS
from optdrive.sim.config import TRAFFIC_MIXES, EnvParams, SimConfig, traffic_mix

Setup = Literal["continuous", "options", "combined", "hybrid"]


@dataclass(frozen=True)
class TrainConfig:
    """One training run: a setup, its seeds, and the protocol."""

    setup: Setup = "hybrid"
    """Master-action interface and learner: continuous (STD3), options (intra-option
    DQN), combined (DQN over option pairs) or hybrid (P-DQN)."""
    seeds: int = 10
    """Seeds R trained side by side (vmapped in one program)."""
    seed: int = 0
    """Base PRNG seed; seed i of the run uses fold_in(PRNGKey(seed), first_seed + i)."""
    first_seed: int = 0
    """Index of the run's first seed: a sweep splits R seeds into groups (runs) whose seeds
    are the same as those of one run of all R."""
    episodes: int = 300
    """Training episodes per seed."""
    episode_steps: int = 5000
    """Environment steps T per episode; each episode is followed by as many gradient steps."""
    warmup_steps: int = 6400
    """Steps of uniformly random (open) master actions before the policy acts and the
    gradient steps start."""
    buffer_size: int = 1_000_000
    """Replay buffer capacity per seed (transitions)."""
    eval_every: int = 10
    """Evaluate every this many episodes (and after the last one)."""
    eval_episodes: int = 10
    """Greedy evaluation episodes E per seed and evaluation (vmapped)."""
    eval_steps: int = 0
    """Steps per evaluation episode; 0: episode_steps."""
    checkpoint_every: int = 10
    """Write the resume checkpoint every this many episodes (and after the last one)."""
    road: str = "circuit"
    """Road preset of the training (and evaluation) simulator."""
    n_vehicles: int = 50
    """Vehicle array size N of the simulator (ego included)."""
    density_min: float = 3.0
    """Lowest traffic density drawn at reset (vehicles / km / lane)."""
    density_max: float = 8.0
    """Highest traffic density drawn at reset (vehicles / km / lane)."""
    traffic: str = "varied"
    """Traffic mix of the training (and evaluation) traffic: one of
    optdrive.sim.config.TRAFFIC_MIXES. The default, varied, has slow drivers 5-10 m/s
    below the limit: slow enough that overtaking them pays under the reward (the paper
    does not give its distribution); mixed: the simulator's own defaults (2-5 m/s)."""
    agent: AgentConfig = field(default_factory=AgentConfig)
    """Learner hyperparameters."""

    def __post_init__(self):
        if self.setup not in SETUPS:
            raise ValueError(f"setup={self.setup!r}: must be one of {SETUPS}")
        positive = ("seeds", "episodes", "episode_steps", "buffer_size", "eval_every")
        for name in positive + ("eval_episodes", "checkpoint_every", "n_vehicles"):
            if getattr(self, name) < 1:
                raise ValueError(f"{name}={getattr(self, name)}: must be >= 1")
        for bad in ("warmup_steps", "eval_steps", "first_seed"):
            if getattr(self, bad) < 0:
                raise ValueError(f"{bad}={getattr(self, bad)}: must be >= 0")
        b = self.agent.batch_size
        if b > self.warmup_steps:
            raise ValueError(
                f"agent.batch_size={b} is larger than warmup_steps={self.warmup_steps}: the "
                "first gradient step would sample more transitions than the buffer holds"
            )
        if self.warmup_steps > self.buffer_size:
            raise ValueError(
                f"warmup_steps={self.warmup_steps} exceeds buffer_size={self.buffer_size}"
            )
        if not 0 <= self.density_min <= self.density_max:
            raise ValueError(
                f"density_min={self.density_min}, density_max={self.density_max}: "
                "need 0 <= density_min <= density_max"
            )
        if self.traffic not in TRAFFIC_MIXES:
            raise ValueError(f"traffic={self.traffic!r}: must be one of {sorted(TRAFFIC_MIXES)}")
        self.sim_config()  # road, n_vehicles: SimConfig checks them

    @property
    def eval_len(self) -> int:
        return self.eval_steps or self.episode_steps

    def sim_config(self) -> SimConfig:
        return SimConfig(n_vehicles=self.n_vehicles, road=self.road)

    def env_params(self) -> EnvParams:
        """The EnvParams of training and evaluation: densities, episode length, traffic."""
        params = EnvParams(
            density_min=self.density_min,
            density_max=self.density_max,
            max_steps=self.episode_steps,
        )
        return traffic_mix(params, self.traffic)

    def replace(self, **kw) -> TrainConfig:
        return dataclasses.replace(self, **kw)

    # -- serialisation (the run directory's config.json) --------------------------------
    def to_dict(self) -> dict:
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, d: dict) -> TrainConfig:
        d = dict(d)
        agent = dict(d.pop("agent", {}))
        for k in ("critic_hidden", "actor_hidden"):
            if k in agent:
                agent[k] = tuple(agent[k])
        known = {f.name for f in dataclasses.fields(cls)}
        unknown = sorted(set(d) - known)
        if unknown:
            raise ValueError(f"config: unknown fields {unknown}")
        return cls(**d, agent=AgentConfig(**agent))

    def to_json(self) -> str:
        return json.dumps(self.to_dict(), indent=2, sort_keys=True)

    def protocol_dict(self) -> dict:
        """The fields a resumed run must share with the run it continues (all but episodes)."""
        d = self.to_dict()
        d.pop("episodes")
        return d
