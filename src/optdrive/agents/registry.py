"""Which learner drives which mode (the modes themselves: `optdrive.options.modes`).

continuous  STD3: TD3 over the bounded low-level action (De Cooman et al. 2023)
options     intra-option clipped double DQN over the 6 options (Algorithm 1)
combined    the same over the 16 (O_v, O_d) pairs (Algorithm 2)
hybrid      P-DQN over (Delta-v~, O_d) (Algorithm 3)
flex        the same over flex's interrupting lateral options (beyond the paper)
cruise      the same over cruise's (target speed, O_d) (beyond the paper)

A new way to drive registers its mode (`options.modes.register_mode`) and its learner here
(`register_learner`).
"""

from __future__ import annotations

from optdrive.agents.base import Learner
from optdrive.agents.config import AgentConfig
from optdrive.agents.options_dqn import OptionsDQN
from optdrive.agents.pdqn import PDQN
from optdrive.agents.td3 import TD3
from optdrive.options.modes import MODES, PAPER_MODES, Mode, get_mode

LEARNERS: dict[str, type[Learner]] = {
    "continuous": TD3,
    "options": OptionsDQN,
    "combined": OptionsDQN,
    "hybrid": PDQN,
    "flex": PDQN,
    "cruise": PDQN,
}

SETUPS = tuple(MODES)
"""Every built-in setup: one per mode, named after it (a setup is the name of a mode as
configs, results and the CLI spell it; see `options.modes`)."""
PAPER_SETUPS = tuple(m.name for m in PAPER_MODES)
"""The paper's four setups, in its order: what the budgets train and the claims judge."""


def register_learner(mode: Mode | str, learner: type[Learner]) -> None:
    """Drive the registered mode `mode` with `learner` (a Learner subclass)."""
    if not (isinstance(learner, type) and issubclass(learner, Learner)):
        raise TypeError(f"learner={learner!r}: must be a subclass of Learner")
    LEARNERS[get_mode(mode).name] = learner


def make_learner(mode: Mode | str, cfg: AgentConfig, obs_size: int) -> Learner:
    """The learner of `mode` (a registered Mode or its name) for observations of obs_size."""
    m = get_mode(mode)  # the error names the choices
    if m.name not in LEARNERS:
        raise ValueError(f"mode={m.name!r}: no learner is registered for it")
    return LEARNERS[m.name](m, cfg, obs_size)
