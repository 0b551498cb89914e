"""Which learner drives which mode (the modes themselves: `optdrive.options.modes`).

continuous  STD3: TD3 over the bounded low-level action (De Cooman et al. 2023)
options     intra-option clipped double DQN over the 6 options (Algorithm 1)
combined    the same over the 16 (O_v, O_d) pairs (Algorithm 2)
hybrid      P-DQN over (Delta-v~, O_d) (Algorithm 3)
"""

from __future__ import annotations

from optdrive.agents.base import Learner
from optdrive.agents.config import AgentConfig
from optdrive.agents.options_dqn import OptionsDQN
from optdrive.agents.pdqn import PDQN
from optdrive.agents.td3 import TD3
from optdrive.options.modes import MODES, get_mode

LEARNERS: dict[str, type[Learner]] = {
    "continuous": TD3,
    "options": OptionsDQN,
    "combined": OptionsDQN,
    "hybrid": PDQN,
}

SETUPS = tuple(MODES)
"""The four setups of the paper: one per mode, named after it."""


def make_learner(setup: str, cfg: AgentConfig, obs_size: int) -> Learner:
    """The learner of `setup` (one of SETUPS) for observations of obs_size."""
    get_mode(setup)  # the error names the choices
    return LEARNERS[setup](setup, cfg, obs_size)
