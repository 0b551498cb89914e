"""Static configuration (fixes array shapes) and traced parameters (may vary, vmap).

`SimConfig` is frozen and hashable: it is a static argument of every jitted function.
`EnvParams` is a pytree of scalars: it may be traced, vmapped (e.g. over densities) and
replaced with `params.replace(field=value)`. The tiers: docs/design.md §2.
"""

from __future__ import annotations

import dataclasses
import math

import jax
import numpy as np
from flax import struct

SCENARIOS = ("random", "overtaking", "cut_in")


@dataclasses.dataclass(frozen=True)
class SimConfig:
    """What fixes array shapes and program structure (static under jit)."""

    n_vehicles: int = 50
    """Array size N: the ego (index 0) plus up to N - 1 other vehicles."""
    n_lanes: int = 3
    """Number of lanes; lane 0 is the rightmost."""
    lane_width: float = 3.6
    """Lane width (m)."""
    road: str = "circuit"
    """Road preset: 'circuit' (default stadium), 'hwsim' (hwsim's CIRCUIT), 'straight'."""
    dt: float = 0.1
    """MDP time step (s)."""
    substeps: int = 1
    """Simulation sub-steps per MDP step (controllers act every sub-step)."""
    scenario: str = "random"
    """Initial-state distribution: 'random', 'overtaking' or 'cut_in'."""
    d_max: float = 150.0
    """Sensing range D_MAX (m); empty observation slots hold phantoms at +-D_MAX."""
    n_obs_vehicles: int = 2
    """Nearest vehicles observed ahead and behind in each observed lane."""
    neighbours: str = "sorted"
    """Neighbour search: 'sorted' (one ordering per step) or 'pairwise' (masked minima)."""

    def __post_init__(self):
        from optdrive.sim.road import ROAD_PRESETS

        _require(self.n_vehicles >= 1, "n_vehicles", self.n_vehicles, "must be >= 1 (the ego)")
        _require(self.n_lanes >= 1, "n_lanes", self.n_lanes, "must be >= 1")
        _require(self.lane_width > 0, "lane_width", self.lane_width, "must be > 0")
        _require(self.dt > 0, "dt", self.dt, "must be > 0")
        _require(self.substeps >= 1, "substeps", self.substeps, "must be >= 1")
        _require(self.d_max > 0, "d_max", self.d_max, "must be > 0")
        _require(self.n_obs_vehicles >= 1, "n_obs_vehicles", self.n_obs_vehicles, "must be >= 1")
        _require(
            self.road in ROAD_PRESETS, "road", self.road, f"must be one of {sorted(ROAD_PRESETS)}"
        )
        _require(
            self.neighbours in ("sorted", "pairwise"),
            "neighbours",
            self.neighbours,
            "must be 'sorted' or 'pairwise'",
        )
        _require(
            self.scenario in SCENARIOS, "scenario", self.scenario, f"must be one of {SCENARIOS}"
        )
        cap = self.capacity
        _require(
            self.n_vehicles <= cap,
            "n_vehicles",
            self.n_vehicles,
            f"more vehicles than fit the road ({cap} at jam spacing {JAM_SPACING} m)",
        )

    @property
    def road_width(self) -> float:
        """Total road width (m)."""
        return self.n_lanes * self.lane_width

    @property
    def road_length(self) -> float:
        """Length of the closed circuit along its reference line (m)."""
        from optdrive.sim.road import make_road

        return make_road(self).length

    @property
    def capacity(self) -> int:
        """Most vehicles that fit on the road at jam spacing."""
        return int(self.n_lanes * math.floor(self.road_length / JAM_SPACING))

    @property
    def sim_dt(self) -> float:
        """Integration step (s)."""
        return self.dt / self.substeps


JAM_SPACING = 10.0
"""Centre-to-centre spacing (m) below which vehicles do not fit (5 m car + 5 m gap)."""
MAX_LENGTH = 12.0
"""Longest vehicle (m) the parameters accept: a rigid lorry, the longest that `optdrive
bench safety --traffic lorry` checks. Denser traffic allows less (validate_params: no
overlap at reset)."""


@struct.dataclass
class EnvParams:
    """Traced environment parameters (SI units); see docs/design.md §2 and §4-§5."""

    # road and episode
    speed_limit: float = 30.0
    """Speed limit (m/s); the ego's desired speed."""
    max_steps: int = 5000
    """Truncation horizon T (MDP steps)."""
    # traffic at reset
    density_min: float = 3.0
    """Lower end of the traffic density drawn at reset (vehicles / km / lane)."""
    density_max: float = 8.0
    """Upper end of the traffic density drawn at reset (vehicles / km / lane)."""
    rule_frac_min: float = 0.3
    """Lower end of the share of rule-based drivers drawn at reset."""
    rule_frac_max: float = 0.7
    """Upper end of the share of rule-based drivers drawn at reset."""
    init_speed_min: float = 0.7
    """Initial speed, lower end, as a fraction of the speed limit."""
    init_speed_max: float = 1.0
    """Initial speed, upper end, as a fraction of the speed limit."""
    spacing_jitter: float = 0.2
    """Longitudinal jitter of the equal spacing at reset, as a fraction of the spacing."""
    length_min: float = 4.0
    length_max: float = 5.0
    width_min: float = 1.6
    width_max: float = 2.1
    # vehicle limits and controllers
    accel_max: float = 5.0
    """Input limit |a| (m/s^2)."""
    steer_max: float = 0.1
    """Input limit |delta| (rad)."""
    v_max: float = 40.0
    """Physical top speed (m/s); the Delta-v upper bound never exceeds it."""
    k_v: float = 3.5
    """Longitudinal controller gain: a = k_v * Delta-v (1/s)."""
    k_d: float = 0.08
    """Lateral controller gain: delta = delta_nom + k_d * Delta-d (rad/m)."""
    lr_frac: float = 0.45
    """Rear axle to centre of gravity distance as a fraction of the length."""
    # IDM
    idm_a: float = 2.5
    idm_b: float = 1.8
    idm_s0: float = 2.0
    idm_T: float = 1.6
    idm_delta: float = 4.0
    # MOBIL
    mobil_p: float = 0.4
    mobil_b_safe: float = 4.0
    mobil_a_th: float = 0.1
    mobil_bias: float = 0.3
    """Keep-right bias (m/s^2): raises the threshold to the left, lowers it to the right."""
    # rule-based driver: desired speed offsets from the limit per type (slow, normal, fast)
    rule_slow_lo: float = -5.0
    rule_slow_hi: float = -2.0
    rule_normal_lo: float = -2.0
    rule_normal_hi: float = 1.0
    rule_fast_lo: float = 1.0
    rule_fast_hi: float = 4.0
    rule_headway: float = 3.0
    """Rule-based driver overtakes a slower leader closer than this time headway (s)."""
    # safety (braking criterion)
    brake_b: float = 5.0
    """Maximum deceleration assumed in the braking criterion (m/s^2)."""
    x_safe: float = 5.0
    """Minimum safe distance of the braking criterion (m)."""
    margin_v: float = 1.5
    """Margin on the Delta-v bounds (m/s)."""
    margin_d: float = 0.15
    """Margin on the Delta-d bounds (m)."""
    safety_layer: float = 1.0
    """1: bounds from the braking criterion (the product); 0: physical limits and road
    edges only (for measuring what the safety layer prevents)."""
    pwl_eps: float = 1e-2
    """The reference action of sigma_pwl is kept this far inside the bounds."""
    # reward
    w_f: float = 0.8
    w_v: float = 1.25
    w_c: float = 0.15
    w_r: float = 0.35
    headway_target: float = 2.0
    """Following-distance penalty grows below this time headway (s)."""
    keep_right_rule: float = 1.0
    """Shape of the keep-right penalty p_R (the paper gives only "not keeping right").
    1: only where the lane to the right is open (sim.reward.right_lane_open: "keep right
    unless overtaking"), 0 while the ego passes a vehicle there or drives beside a queue;
    0: from the lateral position alone, on every step off the rightmost lane (the default
    before 2026-12-22: under it a pass costs more discounted return than it gains,
    docs/results/README.md, `keep_right_rule/`)."""


def _require(ok: bool, field: str, value, why: str) -> None:
    if not ok:
        raise ValueError(f"{field}={value!r}: {why}")


def _concrete(x) -> bool:
    return not isinstance(x, jax.core.Tracer)


def check_density_range(density_min, density_max, owner: str = "") -> None:
    """Raise ValueError naming the field unless 0 <= density_min <= density_max (vehicles /
    km / lane). An end given as None is not checked (traced params cannot be inspected);
    `owner` prefixes the field names in the message (TrainConfig: "env.")."""
    why = "a density must be >= 0 (vehicles / km / lane)"
    for name, value in (("density_min", density_min), ("density_max", density_max)):
        if value is not None:
            _require(bool(value >= 0), owner + name, value, why)
    if density_min is not None and density_max is not None:
        why = f"must be <= {owner}density_max={density_max!r}"
        _require(bool(density_min <= density_max), owner + "density_min", density_min, why)


def validate_params(config: SimConfig, params: EnvParams) -> None:
    """Raise ValueError naming the field when concrete `params` are impossible for `config`.

    Traced parameters are skipped (they cannot be inspected); call this where they are made.
    """
    leaves = {f.name: getattr(params, f.name) for f in dataclasses.fields(params)}
    concrete = {k: v for k, v in leaves.items() if _concrete(v) and np.ndim(v) == 0}
    for name, value in concrete.items():
        _require(bool(np.isfinite(value)), name, value, "must be finite")
    c = concrete.get
    check_density_range(c("density_min"), c("density_max"))
    checks = [
        ("speed_limit", lambda v: v > 0, "must be > 0"),
        ("max_steps", lambda v: v >= 1, "must be >= 1"),
        ("brake_b", lambda v: v > 0, "must be > 0"),
        ("accel_max", lambda v: v > 0, "must be > 0"),
        ("steer_max", lambda v: v > 0, "must be > 0"),
        ("k_v", lambda v: v > 0, "must be > 0"),
        ("k_d", lambda v: v > 0, "must be > 0"),
        ("idm_a", lambda v: v > 0, "must be > 0"),
        ("idm_b", lambda v: v > 0, "must be > 0"),
        ("length_min", lambda v: v > 0, "must be > 0"),
        ("width_min", lambda v: v > 0, "must be > 0"),
        ("rule_frac_min", lambda v: 0 <= v <= 1, "must lie in [0, 1]"),
        ("rule_frac_max", lambda v: 0 <= v <= 1, "must lie in [0, 1]"),
        ("keep_right_rule", lambda v: v in (0, 1), "must be 0 (position) or 1 (unless overtaking)"),
    ]
    for name, ok, why in checks:
        if c(name) is not None:
            _require(bool(ok(c(name))), name, c(name), why)
    for lo, hi in [
        ("rule_frac_min", "rule_frac_max"),
        ("init_speed_min", "init_speed_max"),
        ("length_min", "length_max"),
        ("width_min", "width_max"),
    ]:
        if c(lo) is not None and c(hi) is not None:
            _require(c(lo) <= c(hi), lo, c(lo), f"must be <= {hi}={c(hi)!r}")
    if c("width_max") is not None:
        _require(
            c("width_max") < config.lane_width,
            "width_max",
            c("width_max"),
            f"a vehicle must fit its lane ({config.lane_width} m)",
        )
    if c("length_max") is not None:
        _require(
            c("length_max") <= MAX_LENGTH,
            "length_max",
            c("length_max"),
            f"must be <= {MAX_LENGTH:g} m (a lorry; longer ones are not checked)",
        )
    if None not in (c("length_max"), c("density_max"), c("spacing_jitter")):
        # random traffic starts equally spaced with a jitter of +-spacing_jitter spacings
        # per vehicle: at density_max two neighbours may start this close, centre to centre
        closest = 1000.0 / max(c("density_max"), 1e-9) * (1.0 - 2.0 * c("spacing_jitter"))
        _require(
            config.scenario != "random" or c("length_max") < closest,
            "length_max",
            c("length_max"),
            f"vehicles overlap at reset: at density_max={c('density_max')!r} two may start "
            f"{closest:.3g} m apart (centre to centre, spacing_jitter="
            f"{c('spacing_jitter')!r})",
        )
    if c("density_max") is not None and config.scenario == "random":
        need = max_vehicles_for_density(config, c("density_max"))
        jam = 1000.0 / JAM_SPACING
        _require(
            c("density_max") <= jam,
            "density_max",
            c("density_max"),
            f"more vehicles than fit the road (jam density {jam:g} / km / lane)",
        )
        _require(
            need <= config.n_vehicles,
            "density_max",
            c("density_max"),
            f"needs {need} vehicles (ego included) on this road; raise SimConfig.n_vehicles",
        )


TRAFFIC_MIXES = {
    "mixed": {},
    "idm": {"rule_frac_min": 0.0, "rule_frac_max": 0.0},
    "rule": {"rule_frac_min": 1.0, "rule_frac_max": 1.0},
    "fast": {
        "rule_frac_min": 1.0,
        "rule_frac_max": 1.0,
        "rule_slow_lo": 1.0,
        "rule_slow_hi": 4.0,
        "rule_normal_lo": 1.0,
        "rule_normal_hi": 4.0,
        "rule_fast_lo": 1.0,
        "rule_fast_hi": 4.0,
    },
    "varied": {"rule_slow_lo": -10.0, "rule_slow_hi": -5.0},
    "lorry": {"length_max": 12.0, "width_max": 2.5},
    "spread": {
        "rule_frac_min": 0.5,
        "rule_frac_max": 1.0,
        "rule_slow_lo": -18.0,
        "rule_slow_hi": -10.0,
        "rule_fast_lo": 3.0,
        "rule_fast_hi": 8.0,
    },
}
"""Named traffic mixes: EnvParams fields that differ from the defaults.

mixed: the defaults (30-70 % rule-based drivers of the three speed types, the rest IDM /
MOBIL at the limit); idm: IDM / MOBIL only; rule: rule-based only; fast: rule-based only,
every one wanting 1-4 m/s above the limit (frequent overtaking); varied: the defaults
with the slow drivers 5-10 m/s below the limit (lorries and cautious drivers: slower than
the ~4.2 m/s below the limit at which, under the default reward weights, following costs
more per step than driving in the middle lane); spread: 50-100 % rule-based, slow ones
10-18 m/s below the limit and fast ones 3-8 m/s above it; lorry: the defaults with vehicles
4-12 m long and 1.6-2.5 m wide (cars to rigid lorries)."""


def traffic_mix(params: EnvParams, name: str) -> EnvParams:
    """`params` with the traffic mix `name` (one of TRAFFIC_MIXES) applied."""
    if name not in TRAFFIC_MIXES:
        raise ValueError(f"traffic={name!r}: must be one of {sorted(TRAFFIC_MIXES)}")
    return params.replace(**TRAFFIC_MIXES[name])


def max_vehicles_for_density(config: SimConfig, density: float) -> int:
    """Array size needed for `density` (vehicles / km / lane), the ego included."""
    return 1 + int(math.floor(density * config.n_lanes * config.road_length / 1000.0 + 0.5))


def sized_for(config: SimConfig, densities) -> SimConfig:
    """`config` with arrays large enough for the densest of `densities` (vehicles / km /
    lane): its own n_vehicles where that is larger already."""
    need = max(max_vehicles_for_density(config, float(x)) for x in densities)
    return dataclasses.replace(config, n_vehicles=max(config.n_vehicles, need))


def density_for_vehicles(config: SimConfig, vehicles: int) -> float:
    """The density (vehicles / km / lane) at which random traffic fills `vehicles` slots,
    the ego included: the inverse of max_vehicles_for_density."""
    return (vehicles - 1) / (config.n_lanes * config.road_length / 1000.0)


def fixed_density(params: EnvParams, density) -> EnvParams:
    """`params` whose resets draw exactly `density` (vehicles / km / lane): density_min =
    density_max = density. Pure: vmap it over densities (traced `density`)."""
    return params.replace(density_min=density, density_max=density)


def at_density(config: SimConfig, params: EnvParams, density) -> tuple[SimConfig, EnvParams]:
    """(`config` with arrays large enough for `density`, `params` fixed at it): one
    density's simulator, as sized_for and fixed_density make it."""
    return sized_for(config, [density]), fixed_density(params, density)
