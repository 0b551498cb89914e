"""The six options of the paper's Table 1: targets, safety, initiation and termination.

Options are data (integer ids) plus pure functions of the simulator state. Targets
(v_T, d_T) are fixed functions of the state (Markov). Safe[s; v_T, d_T] checks the targets
against the state-dependent bounds at states interpolated between now and the target
state (the ego moved instantly to d_T at speed v_T, everything else unchanged).
"""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np
from flax import struct

from optdrive.sim.fusion import map_in_chunks
from optdrive.sim.road import Road
from optdrive.sim.safety import ego_bounds
from optdrive.sim.state import SimState

E, M, VD, VI, LL, LR = range(6)
N_OPTIONS = 6
OPTION_NAMES = ("emergency", "maintain", "vel_down", "vel_up", "lane_left", "lane_right")
LONGITUDINAL = (E, M, VD, VI)
"""O_v: options for longitudinal control (index in this tuple = choice in combined modes)."""
LATERAL = (E, M, LL, LR)
"""O_d: options for lateral control."""

# why an option ended (info["termination_reason"])
CONTINUES, PRIMITIVE, REACHED, UNSAFE, TOO_SLOW = range(5)
REASON_NAMES = ("continues", "primitive", "target_reached", "unsafe", "too_slow")


@struct.dataclass
class OptionParams:
    """Option constants (paper, Table 1 and §4.1). Traced like EnvParams."""

    delta_v: float = 2.0
    """Velocity increment of the velocity-change options (m/s)."""
    eps_v: float = 0.01
    """A velocity change ends within this distance of its target (m/s)."""
    eps_d: float = 0.05
    """A lane change ends within this distance of its target (m)."""
    eps_c: float = 0.01
    """'Properly centred' (m): closer than this to its lane centre, a lane change targets the
    next lane; farther, the own centre in that direction (c'_+-1 = c_0). Also the smallest
    lane change that may start (see `status`)."""
    v_min: float = 3.0
    """Lane changes need at least this speed (m/s)."""
    accel_comfort: float = 2.0
    """Largest acceleration a velocity change asks for (m/s^2)."""
    n_interp: int = struct.field(pytree_node=False, default=5)
    """States checked between now and the target state by Safe (static)."""


def lane_offsets(road: Road, d):
    """(c_-1, c_0, c_+1) (...,) (m): offsets from d to the centres of the current lane and
    its neighbours; c_+-1 = c_0 where that lane does not exist."""
    lane = road.lane_of(d)
    c0 = road.lane_center(lane) - d
    cl = jnp.where(lane + 1 < road.n_lanes, road.lane_center(lane + 1) - d, c0)
    cr = jnp.where(lane - 1 >= 0, road.lane_center(lane - 1) - d, c0)
    return cr, c0, cl


def targets(road: Road, oparams: OptionParams, state: SimState):
    """Targets of every option for the ego: (v_T (6,) m/s, d_T (6,) m).

    Inactive directions hold the current value. c'_+-1 = c_0 when the ego is off-centre (by
    more than eps_c) and its own lane's centre is the nearest one in that direction, so a
    lane change keeps one target while it crosses the lane marking (targets stay Markov).

    Velocity changes target the next multiple of delta_v beyond v by more than eps_v (the
    paper's ceil(v / delta_v - 1) delta_v and floor(v / delta_v + 1) delta_v, except within
    eps_v of a multiple, which counts as reached): a velocity change arrives within eps_v
    of its target, and with the paper's formula the next one in the same direction would
    target that same multiple, be reached at once and never change the speed again (the
    ego was stuck at the first multiple it reached). See `status` for the termination.

    A lane change leaves the speed to the bounds (Table 1: v_T inactive): its policy keeps
    v clipped to [v + dv_lo, v + dv_hi], and so does its target, as the emergency option's
    0 is clipped. With v_T = v literally, Safe failed wherever the ego had to brake for its
    current leader, that is, whenever it closed in on a slower car. A lane change could then
    neither start nor continue there, and only the continuous setup learned to overtake
    (docs/results/README.md, diagnosis_velocity).
    """
    v, d = state.v[0], state.d[0]
    dv_lo, dv_hi, dd_lo, dd_hi = state.bounds
    dv = oparams.delta_v
    cr, c0, cl = lane_offsets(road, d)
    c_left = jnp.where(c0 > oparams.eps_c, c0, cl)
    c_right = jnp.where(c0 < -oparams.eps_c, c0, cr)
    ev = oparams.eps_v
    v_t = jnp.stack(
        [
            jnp.clip(0.0, v + dv_lo, v + dv_hi),
            v,
            jnp.maximum(jnp.ceil((v - ev) / dv - 1.0) * dv, 0.0),
            jnp.floor((v + ev) / dv + 1.0) * dv,
            jnp.clip(v, v + dv_lo, v + dv_hi),
            jnp.clip(v, v + dv_lo, v + dv_hi),
        ]
    )
    d_t = jnp.stack([jnp.clip(d, d + dd_lo, d + dd_hi), d, d, d, d + c_left, d + c_right])
    return v_t, d_t


MOVING = (VD, VI, LL, LR)  # options whose target state differs from the current one
SAFE_CHUNKS = 2
"""Loop iterations over which `safe` spreads its target states' bounds (see there)."""


def safe(
    road: Road,
    params,
    oparams: OptionParams,
    state: SimState,
    v_t,
    d_t,
    d_max: float,
    options: tuple[int, ...] = tuple(range(N_OPTIONS)),
):
    """Safe[s; v_T, d_T] of the six options' target pairs (6,): (6,) bool.

    At each of n_interp states between now (lambda = 0) and the target state (lambda = 1),
    with the ego at (v + lambda (v_T - v), d + lambda (d_T - d)), the remaining change to the
    targets must lie inside that state's bounds. lambda = 0 is the paper's definition.
    Only `options` (static ids) are checked; the others are reported unsafe. The bounds at
    lambda = 0 are the state's cached ones (`state.bounds`, fresh after every step and
    reset), and so are those of every lambda for options whose target is the current state
    (e, m): new bounds are computed only for the moving options among `options`.
    """
    lam = jnp.linspace(0.0, 1.0, oparams.n_interp)
    v0, d0 = state.v[0], state.d[0]
    vl = v0 + lam[None, :] * (v_t[:, None] - v0)  # (6, I)
    dl = d0 + lam[None, :] * (d_t[:, None] - d0)

    def bounds_at(v, d):  # the ego moved to (v, d), everything else unchanged
        return jnp.stack(ego_bounds(road, params, state, d_max, ego_vd=(v, d)))

    b = jnp.broadcast_to(state.bounds, (N_OPTIONS, oparams.n_interp, 4))
    moving = np.array([o for o in options if o in MOVING], np.int32)
    if moving.size and oparams.n_interp > 1:
        shape = (moving.size, oparams.n_interp - 1)
        vd = (vl[moving, 1:].reshape(-1), dl[moving, 1:].reshape(-1))
        # In chunks, not one vmapped batch: as one batch, XLA:CPU fused the state's
        # per-vehicle terms (the traffic model's lane decisions behind target_lane) into
        # the batched check and recomputed them for each of the K x (I-1) states, and
        # the options step took twice as long (sim.fusion).
        bm = map_in_chunks(lambda x: bounds_at(*x), vd, SAFE_CHUNKS)
        b = b.at[moving, 1:].set(bm.reshape(*shape, 4))
    tol = 1e-4
    ok_v = (v_t[:, None] - vl >= b[..., 0] - tol) & (v_t[:, None] - vl <= b[..., 1] + tol)
    ok_d = (d_t[:, None] - dl >= b[..., 2] - tol) & (d_t[:, None] - dl <= b[..., 3] + tol)
    checked = np.isin(np.arange(N_OPTIONS), np.array(options, np.int32))
    return jnp.all(ok_v & ok_d, axis=1) & checked


@struct.dataclass
class OptionStatus:
    """What the options can do in one state (all for the ego)."""

    v_t: jnp.ndarray  # (6,) target speeds (m/s)
    d_t: jnp.ndarray  # (6,) target offsets (m)
    safe: jnp.ndarray  # (6,) bool Safe[s; v_T, d_T]
    available: jnp.ndarray  # (6,) bool initiation sets: O_av(s)
    terminates: jnp.ndarray  # (6,) bool termination sets: s in T_o
    reason: jnp.ndarray  # (6,) int32 why o would end here (CONTINUES if it would not)
    off_centre: jnp.ndarray  # () bool the ego is farther than eps_d from its lane's centre


def status(
    road: Road,
    params,
    oparams: OptionParams,
    state: SimState,
    d_max: float,
    options: tuple[int, ...] = tuple(range(N_OPTIONS)),
):
    """Targets, Safe, initiation and termination of the six options in `state`.

    Safe is evaluated for `options` (static ids; default all): the others are reported
    unsafe, hence unavailable (the emergency option is always available). A mode that
    never uses an option need not pay for its check (see `HierarchicalEnv`).
    """
    v_t, d_t = targets(road, oparams, state)
    ok = safe(road, params, oparams, state, v_t, d_t, d_max, options)
    ok = ok.at[E].set(True)  # the emergency option is always available
    v, d = state.v[0], state.d[0]
    # a velocity change ends on the grid of multiples of delta_v (within eps_v): where it
    # arrives at its target. An option runs at least one step, so one started on the grid
    # (whose target is the next multiple, see `targets`) leaves it first.
    on_grid = jnp.abs(v - jnp.round(v / oparams.delta_v) * oparams.delta_v) < oparams.eps_v
    reached_v = on_grid
    reached_d = jnp.abs(d_t - d) < oparams.eps_d
    # Initiation needs |d_T - d| >= eps_c, not eps_d as in Table 1: a lane change ends
    # within eps_d, possibly more than eps_c off-centre, where the target in that direction
    # is the own centre (< eps_d away); with eps_d the option could never start again there
    # and the ego would be stuck in its lane on that side. Here it starts, re-centres and
    # ends at once, after which the next lane is the target.
    too_small = jnp.abs(d_t - d) < oparams.eps_c
    slow = v < oparams.v_min
    idx = jnp.arange(N_OPTIONS)
    is_vel = (idx == VD) | (idx == VI)
    is_lane = (idx == LL) | (idx == LR)
    primitive = (idx == E) | (idx == M)
    available = jnp.where(is_lane, ~too_small & ~slow & ok, ok)
    reached = jnp.where(is_vel, reached_v, jnp.where(is_lane, reached_d, False))
    too_slow = is_lane & slow
    unsafe = ~ok & ~primitive
    terminates = primitive | reached | too_slow | unsafe
    reason = jnp.select(
        [primitive, reached, too_slow, unsafe],
        [PRIMITIVE, REACHED, TOO_SLOW, UNSAFE],
        CONTINUES,
    ).astype(jnp.int32)
    off_centre = jnp.abs(lane_offsets(road, d)[1]) > oparams.eps_d
    return OptionStatus(v_t, d_t, ok, available, terminates, reason, off_centre)
