"""The ways to drive (paper, Fig. 4): one registry of master-action interfaces.

A `Mode` is everything that differs between the ways to drive: the master action's format,
the options it may choose (Safe is evaluated for these only), which choices are open, and
how a master action becomes the low-level action. Everything else (the hierarchy, the
learners, Gymnasium, the benchmarks, the CLI, the experiments) takes a Mode from `MODES`
and asks it; nothing outside this module branches on a mode's name. Beside the paper's
four (`PAPER_MODES`) it holds two of ours, `flex` (hybrid with interrupting lateral
options) and `cruise` (hybrid with a target-speed longitudinal option); another is one new
subclass registered with `register_mode` (and a learner for it in `agents.registry`).

A master action is stored as a pair (a_cont (C,) float in [-1, 1], a_disc () int in
[0, n_choices)) (the replay buffer's and Gymnasium's format); `Mode.master` turns the pair
into what `HierarchicalEnv.step` takes:
  continuous  C = 2, n = 1   x (2,)                 (Delta-v, Delta-d) through sigma_pwl
  options     C = 0, n = 6   o ()                   one option for both directions
  combined    C = 0, n = 16  a () = 4 i_v + i_d     (O_v[i_v], O_d[i_d])
  hybrid      C = 1, n = 4   (x_v (), i_d ())       Delta-v through sigma_pwl, O_d[i_d]
  flex        C = 1, n = 4   (x_v (), i_d ())       as hybrid, lateral options interruptible
  cruise      C = 1, n = 4   (x_v (), i_d ())       as hybrid, x_v a target speed
with O_v = LONGITUDINAL = (e, m, vd, vi) and O_d = LATERAL = (e, m, ll, lr). n is the size
of the action mask (continuous: one always-open entry).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, ClassVar, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from optdrive.options import core
from optdrive.options.core import LATERAL, LONGITUDINAL, N_OPTIONS, OPTION_NAMES, OptionStatus
from optdrive.sim.env import Env

N_LAT = len(LATERAL)
# NumPy, not jnp: importing this module must not start the JAX backend (the CLI sets the
# host device count before that)
_ALL = np.arange(N_OPTIONS, dtype=np.int32)
_LONG = np.array(LONGITUDINAL, np.int32)
_LAT = np.array(LATERAL, np.int32)


def combined_index(i_v, i_d):
    """Choice a of the combined mode for the pair (O_v[i_v], O_d[i_d])."""
    return i_v * N_LAT + i_d


def combined_pair(a):
    """(i_v, i_d) of the combined mode's choice a (the inverse of `combined_index`)."""
    return a // N_LAT, a % N_LAT


# ---- choosing among options (one direction) ---------------------------------------------
def open_choices(st: OptionStatus, prev, choices):
    """(K,) open choices among option ids `choices` (K,) given the active id `prev` ()
    (-1: none), and whether `prev` terminates (): a new option is chosen only where the
    active one terminates; until then only the active one is open."""
    choices = jnp.asarray(choices)
    term = (prev < 0) | st.terminates[jnp.maximum(prev, 0)]
    hot = choices == prev
    return jnp.where(term, st.available[choices], hot), term


def choose(st: OptionStatus, prev, choices, pick, opened=open_choices):
    """(chosen option id (), overridden (), termination reason of prev ()) for the pick ()
    among `choices`: a pick outside the open choices (`opened`: open_choices or a mode's
    own rule with its signature) keeps the active option, or takes the emergency option
    where the active one terminates."""
    mask, term = opened(st, prev, jnp.asarray(choices))
    return pick_open(st, prev, choices, pick, mask, term)


def pick_open(st: OptionStatus, prev, choices, pick, mask, term):
    """`choose` given its rule's answer: the open choices mask (K,) and whether prev
    terminates ()."""
    choices = jnp.asarray(choices)
    pick = jnp.clip(pick, 0, choices.shape[0] - 1)
    ok = mask[pick]
    chosen = jnp.where(ok, choices[pick], jnp.where(term, core.E, prev))
    reason = jnp.where(prev < 0, core.CONTINUES, st.reason[jnp.maximum(prev, 0)])
    reason = jnp.where(term & (prev >= 0), reason, core.CONTINUES)
    return chosen.astype(jnp.int32), ~ok, reason


class StepRefs(NamedTuple):
    """What a mode reads of one step to turn its master action into the low-level action.

    dv, dd (N_OPTIONS,): each option's reference (Delta-v m/s, Delta-d m) in `sim`
    (options.references.references); status: the options' status in `sim`."""

    env: Env
    sim: Any  # SimState
    params: Any  # EnvParams
    status: OptionStatus
    dv: jnp.ndarray
    dd: jnp.ndarray

    def action(self, dv, dd):
        """The normalised low-level action (2,) that asks for the references (dv, dd)."""
        return self.env.reference_to_action(self.sim, dv, dd, self.params)


# ---- the modes -----------------------------------------------------------------------------
@dataclass(frozen=True)
class Mode:
    """One action interface of the master policy (static: hashable, no arrays).

    Subclasses implement `mask`, `low_level`, `master`, `choice_names` and the two labels
    used in error messages; the base derives the rest from cont_dim and n_choices."""

    name: str
    cont_dim: int
    """C: continuous parts of a master action, each in [-1, 1]."""
    n_choices: int
    """Size of the action mask: the discrete choices (1 for continuous: always open)."""
    options: tuple[int, ...]
    """The options this mode can choose: Safe is evaluated for these only."""

    discrete: ClassVar[bool] = True
    """Whether the master makes a discrete choice (an option or a pair of them)."""
    direct: ClassVar[bool] = False
    """Whether the master's action is the low-level action itself (no options): then the
    simulator is driven directly and its state needs no hierarchy around it."""
    cont_label: ClassVar[str] = "continuous part"
    """What the continuous part is, for error messages."""
    choice_label: ClassVar[str] = "choice"
    """What the discrete choice is, for error messages."""

    def __str__(self) -> str:
        return self.name

    @property
    def choice_names(self) -> tuple[str, ...]:
        """A name per entry of the action mask."""
        raise NotImplementedError

    def mask(self, st: OptionStatus, active) -> jnp.ndarray:
        """Open master choices (n_choices,) bool given the status and the active ids (2,)."""
        raise NotImplementedError

    def low_level(self, refs: StepRefs, active, action):
        """Master action -> (normalised low-level action (2,), new active ids (2,), info
        with "option_overridden" () and, where options run, "termination_reason" (2,))."""
        raise NotImplementedError

    def master(self, a_cont, a_disc):
        """Stored pair (a_cont (C,), a_disc ()) -> the master action of HierarchicalEnv."""
        raise NotImplementedError

    def pair(self, action):
        """Master action -> stored pair (a_cont (C,) float32, a_disc () int32)."""
        return jnp.zeros(0, jnp.float32), jnp.asarray(action, jnp.int32)

    def learner_reward(self, reward, info):
        """The reward the learner stores for a step (), from the environment's `reward` ()
        and the step's info: the environment's own here; a mode may add a cost of its
        interface (Flex: switching options) that the tests and metrics never see."""
        return reward

    def random(self, key, mask):
        """A uniformly random master action: continuous parts uniform in [-1, 1], the
        discrete choice uniform over the open entries of mask (n_choices,) bool."""
        k_cont, k_pick = jax.random.split(key)
        x = jax.random.uniform(k_cont, (self.cont_dim,), minval=-1.0, maxval=1.0)
        pick = jax.random.categorical(k_pick, jnp.where(mask, 0.0, -jnp.inf))
        return self.master(x, pick.astype(jnp.int32))


@dataclass(frozen=True)
class Continuous(Mode):
    """The master's action is the low-level action x (2,) through sigma_pwl (STD3)."""

    discrete: ClassVar[bool] = False
    direct: ClassVar[bool] = True
    cont_label: ClassVar[str] = "(Delta-v, Delta-d)"

    @property
    def choice_names(self):
        return ("mu",)

    def mask(self, st, active):
        return jnp.ones(1, bool)

    def low_level(self, refs, active, action):
        return jnp.asarray(action, jnp.float32), active, {"option_overridden": jnp.zeros((), bool)}

    def master(self, a_cont, a_disc):
        return a_cont

    def pair(self, action):
        return jnp.asarray(action, jnp.float32), jnp.zeros((), jnp.int32)


@dataclass(frozen=True)
class Options(Mode):
    """One option for both directions, chosen where the active one terminates."""

    choice_label: ClassVar[str] = "option"

    @property
    def choice_names(self):
        return OPTION_NAMES

    def mask(self, st, active):
        return open_choices(st, active[0], _ALL)[0]

    def low_level(self, refs, active, action):
        pick = jnp.asarray(action, jnp.int32)
        o, over, why = choose(refs.status, active[0], _ALL, pick)
        info = {"option_overridden": over, "termination_reason": jnp.stack([why, why])}
        return refs.action(refs.dv[o], refs.dd[o]), jnp.stack([o, o]), info

    def master(self, a_cont, a_disc):
        return a_disc


@dataclass(frozen=True)
class Combined(Mode):
    """A pair (O_v[i_v], O_d[i_d]) as one choice a = 4 i_v + i_d; each direction's option
    is kept until it terminates."""

    choice_label: ClassVar[str] = "(O_v, O_d) pair"

    @property
    def choice_names(self):
        pairs = (combined_pair(a) for a in range(self.n_choices))
        return tuple(
            f"{OPTION_NAMES[LONGITUDINAL[i]]}+{OPTION_NAMES[LATERAL[j]]}" for i, j in pairs
        )

    def mask(self, st, active):
        mv = open_choices(st, active[0], _LONG)[0]
        md = open_choices(st, active[1], _LAT)[0]
        return (mv[:, None] & md[None, :]).reshape(-1)

    def low_level(self, refs, active, action):
        i_v, i_d = combined_pair(jnp.asarray(action, jnp.int32))
        ov, over_v, why_v = choose(refs.status, active[0], _LONG, i_v)
        od, over_d, why_d = choose(refs.status, active[1], _LAT, i_d)
        info = {
            "option_overridden": over_v | over_d,
            "termination_reason": jnp.stack([why_v, why_d]),
        }
        return refs.action(refs.dv[ov], refs.dd[od]), jnp.stack([ov, od]), info

    def master(self, a_cont, a_disc):
        return a_disc


@dataclass(frozen=True)
class Hybrid(Mode):
    """Delta-v through sigma_pwl (one continuous part) and a lateral option O_d[i_d].

    Ours derive from it through two hooks: `lateral_rule` (which lateral options are open
    given the active one) and `speed_change` (the continuous part -> Delta-v); and
    `lateral_info` adds a mode's own entries to the step's info."""

    cont_label: ClassVar[str] = "normalised Delta-v"
    choice_label: ClassVar[str] = "lateral option"
    lateral_rule: ClassVar = staticmethod(open_choices)
    """(status, active lateral id, choices (K,)) -> ((K,) open choices, active terminates ())."""

    @property
    def choice_names(self):
        return tuple(f"mu+{OPTION_NAMES[o]}" for o in LATERAL)

    def mask(self, st, active):
        return self.lateral_rule(st, active[1], _LAT)[0]

    def speed_change(self, refs: StepRefs, x_v):
        """Delta-v (m/s, ()) the continuous part x_v () asks: sigma_pwl onto the bounds."""
        x = jnp.stack([x_v, 0.0])
        return refs.env.action_to_reference(refs.sim, x, refs.params)[0]

    def lateral_info(self, prev, chosen, term) -> dict:
        """A mode's own info entries from the active lateral id before the step (), the
        chosen one () and whether the active one terminated ()."""
        return {}

    def low_level(self, refs, active, action):
        x_v, pick = action
        mask, term = self.lateral_rule(refs.status, active[1], _LAT)
        pick = jnp.asarray(pick, jnp.int32)
        od, over, why_d = pick_open(refs.status, active[1], _LAT, pick, mask, term)
        dv = self.speed_change(refs, jnp.asarray(x_v, jnp.float32))
        info = {
            "option_overridden": over,
            **self.lateral_info(active[1], od, term),
            "termination_reason": jnp.stack([jnp.zeros((), jnp.int32), why_d]),
        }
        active = jnp.stack([-jnp.ones((), jnp.int32), od])
        return refs.action(dv, refs.dd[od]), active, info

    def master(self, a_cont, a_disc):
        return (a_cont[0], a_disc)

    def pair(self, action):
        x, pick = action
        return jnp.reshape(jnp.asarray(x, jnp.float32), (1,)), jnp.asarray(pick, jnp.int32)


def interrupting_choices(st: OptionStatus, prev, choices):
    """As `open_choices`, with every available option open at every step, whether the
    active one terminates or not (interrupting options, Sutton, Precup and Singh 1999, §6);
    the active one stays open until it terminates: ((K,) open choices, terminates ())."""
    choices = jnp.asarray(choices)
    _, term = open_choices(st, prev, choices)
    return st.available[choices] | ((choices == prev) & ~term), term


def centring_choices(st: OptionStatus, prev, choices):
    """As `open_choices`, but where a new choice is open and the ego is off its lane's
    centre (between the lanes, after a lane change cut by its safety check), only the
    available lane changes are open (each targets the nearest centre on its side: resume
    or revert), unless none is; then the emergency option holds the lane position."""
    choices = jnp.asarray(choices)
    mask, term = open_choices(st, prev, choices)
    changes = mask & ((choices == core.LL) | (choices == core.LR))
    restrict = term & st.off_centre & changes.any()
    return jnp.where(restrict, changes, mask), term


@dataclass(frozen=True)
class Flex(Hybrid):
    """Hybrid with interrupting lateral options and a deliberation cost (beyond the paper).

    As `Hybrid` (Delta-v through sigma_pwl, a lateral option O_d[i_d]), but every available
    lateral option is open at every step, not only where the active one terminates: the
    master may stop, reverse or resume a lane change at once (the paper's master holds the
    ego between the lanes for seconds after a cut change, docs/results/README.md,
    `lane_change_cuts/`). Each switch away from a lane change that has not terminated costs
    `deliberation_cost` in the learner's stored reward only (Harb et al. 2018, "When waiting
    is not an option"): the tests, metrics and benchmarks score the paper's reward. The
    safety guarantee is the options' own: a lateral option starts only where Safe holds."""

    deliberation_cost: float = 0.01
    """Stored-reward cost (per switch) of interrupting an unfinished option; set before any
    run to one step's typical margin between the drivers (~0.01 of a reward of ~0.95 a
    step), so an interruption must buy at least that."""

    lateral_rule: ClassVar = staticmethod(interrupting_choices)

    def lateral_info(self, prev, chosen, term):
        # a pick that replaced an active option that had not terminated
        return {"option_switched": (prev >= 0) & ~term & (chosen != prev)}

    def learner_reward(self, reward, info):
        return reward - self.deliberation_cost * info["option_switched"]


@dataclass(frozen=True)
class Cruise(Hybrid):
    """Hybrid with a target-speed longitudinal option and lane-centred lateral choices
    (beyond the paper; after its future work, "options for longitudinal control with more
    flexible velocity adaptation").

    The continuous part names a target speed v* (m/s; `target_speed`: the limit at x = 0),
    not a Delta-v: the option asks a = clip((v* - v) / time_constant, +-accel), so a held target
    is reached without overshoot and then held exactly (hybrid's Delta-v saws: its RMS
    jerk is the roughest of the drivers), with a jerk of at most accel / time_constant on
    the way. The master re-decides v* at every step (Markov: a variant that held the last
    acceleration to bound the jerk of every change learned far slower, docs/results
    README, `levers/`). Lateral options are hybrid's, except that between the lanes a new
    choice must be a lane change where one is available (`centring_choices`): the paper's
    master held the ego there for seconds after a cut change. The safety guarantee is
    hybrid's: a lane change starts only where Safe holds, and every step's Delta-v is
    clipped into the braking-criterion bounds, which may brake harder than `accel`."""

    accel: float = 2.0
    """Largest acceleration or deceleration (m/s^2) the option asks for (the velocity
    options' accel_comfort); the bounds alone may brake harder."""
    time_constant: float = 2.0
    """Time constant (s) of the speed's approach to its target: the asked acceleration
    shrinks with the speed error, so the speed settles on v* without overshoot. Why not
    1 s: the master closes a loop through the speed it observes, and with dt / tau = 0.1 a
    policy whose target falls by more than 19 m/s per m/s of speed makes that loop flip the
    acceleration every step; a trained actor did (-18, a 2-step limit cycle of +-1.8 m/s^2
    at 27.3 m/s, RMS jerk 6.7 m/s^3); 2 s doubles that margin."""

    speed_knots: tuple[tuple[float, float], ...] = (
        (-1.0, 0.0),
        (-0.2, 1.0),
        (0.2, 1.0),
        (1.0, 1.5),
    )
    """(x, v* / speed limit) knots of `target_speed`, x increasing from -1 to 1."""

    cont_label: ClassVar[str] = "normalised target speed"
    lateral_rule: ClassVar = staticmethod(centring_choices)

    def target_speed(self, x, params):
        """Target speed v* (m/s) of the continuous part x in [-1, 1] (clipped), piecewise
        linear through `speed_knots` (x, v* / speed limit): 0 at -1, the limit over
        [-0.2, 0.2], 1.5 x the limit at 1. Why the plateau: the trained actor climbs in x
        until the slope of v* falls below what its critic's twins' pessimism lets it see
        (docs/results README): with the limit at a single x it stopped 0.07 short (2 m/s),
        on a plateau tilted +-2 % at its lower knee (0.6 m/s short); flat, the knee is the
        limit. With the limit at x = 1 the tanh had to saturate to drive at it."""
        xk, vk = (np.asarray(k, np.float32) for k in zip(*self.speed_knots, strict=True))
        x = jnp.clip(x, -1.0, 1.0)
        return params.speed_limit * jnp.interp(x, xk, vk)

    def speed_change(self, refs, x_v):
        v_t = self.target_speed(x_v, refs.params)
        a = jnp.clip((v_t - refs.sim.v[0]) / self.time_constant, -self.accel, self.accel)
        # the speed controller accelerates at k_v x Delta-v (references.references)
        return jnp.clip(a / refs.params.k_v, refs.sim.bounds[0], refs.sim.bounds[1])


CONTINUOUS = Continuous("continuous", 2, 1, ())
OPTIONS = Options("options", 0, N_OPTIONS, tuple(range(N_OPTIONS)))
COMBINED = Combined("combined", 0, len(LONGITUDINAL) * N_LAT, tuple(range(N_OPTIONS)))
HYBRID = Hybrid("hybrid", 1, N_LAT, LATERAL)
FLEX = Flex("flex", 1, N_LAT, LATERAL)
CRUISE = Cruise("cruise", 1, N_LAT, LATERAL)

PAPER_MODES = (CONTINUOUS, OPTIONS, COMBINED, HYBRID)
"""The paper's four ways to drive, in its order (what its claims are about)."""
MODES: dict[str, Mode] = {m.name: m for m in (*PAPER_MODES, FLEX, CRUISE)}
"""The registered modes by name: the paper's four, in its order, then ours (flex, cruise),
then any registered."""


def register_mode(mode: Mode) -> Mode:
    """Add `mode` to MODES (a ValueError if its name is taken by another mode)."""
    if not isinstance(mode, Mode):
        raise TypeError(f"mode={mode!r}: must be a Mode")
    if MODES.get(mode.name, mode) != mode:
        raise ValueError(f"mode={mode.name!r}: a different mode is registered under that name")
    MODES[mode.name] = mode
    return mode


def get_mode(mode: str | Mode) -> Mode:
    """The registered mode named `mode` (a Mode is returned as it is); a ValueError naming
    the choices otherwise."""
    if isinstance(mode, Mode):
        return mode
    if mode not in MODES:
        raise ValueError(f"mode={mode!r}: must be one of {tuple(MODES)}")
    return MODES[mode]
