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
from optdrive.agents.registry import LEARNERS, SETUPS
from optdrive.sim.config import (
    TRAFFIC_MIXES,
    EnvParams,
    SimConfig,
    check_density_range,
    traffic_mix,
)

Setup = Literal[SETUPS]  # the built-in setups (a registered one is checked at run time)

LEGACY_FIELDS = {"road": "sim", "n_vehicles": "sim", "density_min": "env", "density_max": "env"}
"""Flat fields of configs written before TrainConfig held a SimConfig and an EnvParams."""


@dataclass(frozen=True)
class TrainConfig:
    """One training run: a setup, its seeds, and the protocol."""

    setup: Setup = "hybrid"
    """Master-action interface and learner: continuous (STD3), options (intra-option
    DQN), combined (DQN over option pairs), hybrid (P-DQN), flex (P-DQN over
    interrupting lateral options) or cruise (flex with a target speed); the last two are
    beyond the paper."""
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
    sim: SimConfig = field(default_factory=SimConfig)
    """The simulator of training and evaluation (road, vehicle array size N, ...; its
    scenario must be 'random': the tests put the policies in the other scenarios)."""
    env: EnvParams = field(default_factory=EnvParams)
    """The traced environment parameters of training and evaluation: the densities drawn
    at reset (density_min, density_max), the reward, the drivers. Two parts are set
    elsewhere: max_steps by episode_steps, and the fields of the traffic mix by traffic."""
    traffic: str = "varied"
    """Traffic mix of the training (and evaluation) traffic: one of
    optdrive.sim.config.TRAFFIC_MIXES. The default, varied, has slow drivers 5-10 m/s
    below the limit: slow enough that overtaking them pays under the reward (the paper
    does not give its distribution); mixed: the simulator's own defaults (2-5 m/s)."""
    agent: AgentConfig = field(default_factory=AgentConfig)
    """Learner hyperparameters."""

    def __post_init__(self):
        if self.setup not in LEARNERS:  # the registered modes that have a learner
            raise ValueError(f"setup={self.setup!r}: must be one of {tuple(LEARNERS)}")
        positive = ("seeds", "episodes", "episode_steps", "buffer_size", "eval_every")
        for name in positive + ("eval_episodes", "checkpoint_every"):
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
        if not isinstance(self.sim, SimConfig) or not isinstance(self.env, EnvParams):
            raise TypeError("sim, env: must be a SimConfig and an EnvParams")
        if self.sim.scenario != "random":
            raise ValueError(f"sim.scenario={self.sim.scenario!r}: training draws 'random' states")
        e = self.env
        check_density_range(e.density_min, e.density_max, owner="env.")
        if self.traffic not in TRAFFIC_MIXES:
            raise ValueError(f"traffic={self.traffic!r}: must be one of {sorted(TRAFFIC_MIXES)}")
        default = EnvParams()
        if e.max_steps != default.max_steps and e.max_steps != self.episode_steps:
            raise ValueError(f"env.max_steps={e.max_steps}: set by episode_steps; leave it")
        for k, v in TRAFFIC_MIXES[self.traffic].items():  # no silent override
            if getattr(e, k) != getattr(default, k) and getattr(e, k) != v:
                raise ValueError(
                    f"env.{k}={getattr(e, k)}: traffic={self.traffic!r} sets it to {v} "
                    "(choose traffic='mixed' to set it yourself)"
                )

    @property
    def eval_len(self) -> int:
        return self.eval_steps or self.episode_steps

    def sim_config(self) -> SimConfig:
        return self.sim

    def env_params(self) -> EnvParams:
        """The EnvParams of training and evaluation: `env` with the traffic mix applied and
        episodes of episode_steps."""
        return traffic_mix(self.env, self.traffic).replace(max_steps=self.episode_steps)

    def replace(self, **kw) -> TrainConfig:
        return dataclasses.replace(self, **kw)

    # -- serialisation (the run directory's config.json) --------------------------------
    def to_dict(self) -> dict:
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, d: dict) -> TrainConfig:
        """The config of a to_dict (a run's config.json); fields added since it was
        written read as their defaults, but for env.keep_right_rule: 0, the reward those
        runs had. Configs written before `sim` and `env` (flat road, n_vehicles,
        density_min, density_max) read as the same configuration."""
        d = dict(d)
        agent = dict(d.pop("agent", {}))
        for k in ("critic_hidden", "actor_hidden"):
            if k in agent:
                agent[k] = tuple(agent[k])
        sim, env = dict(d.pop("sim", {})), dict(d.pop("env", {}))
        for old, part in LEGACY_FIELDS.items():
            if old in d:
                (sim if part == "sim" else env)[old] = d.pop(old)
        # configs written before the keep-right rule trained under the position-only p_R
        env.setdefault("keep_right_rule", 0.0)
        for name, got, typ in (
            ("config", d, cls),
            ("sim", sim, SimConfig),
            ("env", env, EnvParams),
        ):
            unknown = sorted(set(got) - {f.name for f in dataclasses.fields(typ)})
            if unknown:
                raise ValueError(f"{name}: unknown fields {unknown}")
        return cls(**d, sim=SimConfig(**sim), env=EnvParams(**env), agent=AgentConfig(**agent))

    def to_json(self) -> str:
        return json.dumps(self.to_dict(), indent=2, sort_keys=True)

    def protocol_dict(self) -> dict:
        """The fields a resumed run must share with the run it continues (all but episodes)."""
        d = self.to_dict()
        d.pop("episodes")
        return d
