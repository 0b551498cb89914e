"""The four ways to drive (paper, Fig. 4): one registry of their action interfaces.

Every other place (the hierarchy, the learners, Gymnasium, the benchmarks, the CLI, the
experiments) takes the modes, their sizes and their action formats from `MODES`.

A master action is stored as a pair (a_cont (C,) float in [-1, 1], a_disc () int in
[0, n_choices)) (the replay buffer's format); `Mode.master` turns the pair into what
`HierarchicalEnv.step` takes:
  continuous  C = 2, n = 1   x (2,)                 (Delta-v, Delta-d) through sigma_pwl
  options     C = 0, n = 6   o ()                   one option for both directions
  combined    C = 0, n = 16  a () = 4 i_v + i_d     (O_v[i_v], O_d[i_d])
  hybrid      C = 1, n = 4   (x_v (), i_d ())       Delta-v through sigma_pwl, O_d[i_d]
with O_v = LONGITUDINAL = (e, m, vd, vi) and O_d = LATERAL = (e, m, ll, lr). n is the size
of the action mask (continuous: one always-open entry).
"""

from __future__ import annotations

from dataclasses import dataclass

import jax
import jax.numpy as jnp

from optdrive.options.core import LATERAL, LONGITUDINAL, N_OPTIONS, OPTION_NAMES

N_LAT = len(LATERAL)


def combined_index(i_v, i_d):
    """Choice a of the combined mode for the pair (O_v[i_v], O_d[i_d])."""
    return i_v * N_LAT + i_d


def combined_pair(a):
    """(i_v, i_d) of the combined mode's choice a (the inverse of `combined_index`)."""
    return a // N_LAT, a % N_LAT


@dataclass(frozen=True)
class Mode:
    """One action interface of the master policy (static: hashable, no arrays)."""

    name: str
    cont_dim: int
    """C: continuous parts of a master action, each in [-1, 1]."""
    n_choices: int
    """Size of the action mask: the discrete choices (1 for continuous: always open)."""
    options: tuple[int, ...]
    """The options this mode can choose: Safe is evaluated for these only."""

    @property
    def discrete(self) -> bool:
        """Whether the master makes a discrete choice (an option or a pair of them)."""
        return self.name != "continuous"

    @property
    def choice_names(self) -> tuple[str, ...]:
        """A name per entry of the action mask: options 'lane_left', combined
        'vel_up+lane_left' (O_v[i_v]+O_d[i_d]), hybrid 'mu+lane_left', continuous 'mu'."""
        if self.name == "continuous":
            return ("mu",)
        if self.name == "options":
            return OPTION_NAMES
        if self.name == "hybrid":
            return tuple(f"mu+{OPTION_NAMES[o]}" for o in LATERAL)
        pairs = (combined_pair(a) for a in range(self.n_choices))
        return tuple(
            f"{OPTION_NAMES[LONGITUDINAL[i]]}+{OPTION_NAMES[LATERAL[j]]}" for i, j in pairs
        )

    def master(self, a_cont, a_disc):
        """Stored pair (a_cont (C,), a_disc ()) -> the master action of HierarchicalEnv."""
        if self.name == "continuous":
            return a_cont
        if self.name == "hybrid":
            return (a_cont[0], a_disc)
        return a_disc

    def pair(self, action):
        """Master action -> stored pair (a_cont (C,) float32, a_disc () int32)."""
        if self.name == "continuous":
            return jnp.asarray(action, jnp.float32), jnp.zeros((), jnp.int32)
        if self.name == "hybrid":
            x, pick = action
            return jnp.reshape(jnp.asarray(x, jnp.float32), (1,)), jnp.asarray(pick, jnp.int32)
        return jnp.zeros(0, jnp.float32), jnp.asarray(action, jnp.int32)

    def random(self, key, mask):
        """A uniformly random master action: continuous parts uniform in [-1, 1], the
        discrete choice uniform over the open entries of mask (n_choices,) bool."""
        k_cont, k_pick = jax.random.split(key)
        x = jax.random.uniform(k_cont, (self.cont_dim,), minval=-1.0, maxval=1.0)
        pick = jax.random.categorical(k_pick, jnp.where(mask, 0.0, -jnp.inf))
        return self.master(x, pick.astype(jnp.int32))


MODES: dict[str, Mode] = {
    "continuous": Mode("continuous", 2, 1, ()),
    "options": Mode("options", 0, N_OPTIONS, tuple(range(N_OPTIONS))),
    "combined": Mode("combined", 0, len(LONGITUDINAL) * N_LAT, tuple(range(N_OPTIONS))),
    "hybrid": Mode("hybrid", 1, N_LAT, LATERAL),
}
"""The four modes by name, in the paper's order."""


def get_mode(name: str) -> Mode:
    """The registered mode `name`; a ValueError naming the choices otherwise."""
    if name not in MODES:
        raise ValueError(f"mode={name!r}: must be one of {tuple(MODES)}")
    return MODES[name]
