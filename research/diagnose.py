"""Why the option policies do not overtake: measurements before any fix (issue 17).

    python -m research.diagnose --out docs/results/diagnosis

writes `diagnosis.json` and `diagnosis.md` (`--help`: the budget, the densities, the runs
and shipped policies read) with:

1. Scripted option sequences (options mode, one option at a time) and their discounted
   returns (gamma = 0.99) and mean reward per step under the environment's reward:
   - `follow`: never change lanes; speed up to the limit where it is safe (vel_up, else
     maintain, else vel_down, else emergency);
   - `overtake`: the same, plus lane_left when a slower leader blocks the ego, and
     lane_right once the lane to the right is free of a blocking leader.
   On the overtaking benchmark and from initial states of the training traffic.
2. How often the lane changes are open at decision states (no option running), per
   density, with the reasons when they are not: no lane on that side, too slow, the speed
   bound now (v_T - v outside the Delta-v bounds; never since lane changes clip v_T), a vehicle
   beside now (lateral bound), or the target state on the way (the interpolated states).
   Counted over all decision states and over those where a slower leader blocks the ego.
3. The training traffic against the tests: desired speeds of the traffic and how often
   the ego meets a leader slow enough that overtaking could pay.

4. With `--runs DIR ...` (training unit folders, e.g. runs/reproduce/train/options-g0):
   lane changes started per seed and episode, by an exploring or a greedy choice, and
   completed (from each run's episodes.csv), the Q-values of the lateral choices at
   the overtaking benchmark's start state at every evaluated episode (params/ep*.npz),
   and the final policy against the IDM/MOBIL ego on the run's own training traffic and
   on the overtaking benchmark.
5. With `--runs`: the critic against Monte-Carlo returns of its greedy policy.
6. With `--pretrained SETUP ...` (the shipped policies) at `--blocked-densities`: in the
   states where the ego is blocked in the right lane (a slower leader ahead) and a
   lane change to the left is open, how often the greedy policy takes it, and whether
   it should: at the first such state of each episode after `--blocked-after` steps,
   Q(lane left) - Q(greedy choice) against the Monte-Carlo return of "lane left there,
   then greedy" minus that of the greedy policy itself (the same episode up to that
   state, gamma-discounted over `--steps` steps after it).
"""

from __future__ import annotations

import dataclasses
import json
import warnings
from dataclasses import dataclass
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import tyro

from optdrive.agents.greedy import LearnerPolicy
from optdrive.options.core import LL, LR, VD, VI, E, M
from optdrive.options.hierarchy import HierarchicalEnv
from optdrive.rollout import rollout, rollouts
from optdrive.rollout.metrics import (
    COSTS,
    episode_metrics,
    lane_change_steps,
    reward_costs,
    trace_penalties,
)
from optdrive.sim import EnvParams, SimConfig
from optdrive.sim.config import max_vehicles_for_density, traffic_mix
from optdrive.sim.env import Env
from optdrive.sim.reward import PENALTIES, penalty_weights
from optdrive.sim.state import IDM, RULE_FAST, RULE_NORMAL, RULE_SLOW

BLOCK_GAP = 80.0
"""A leader closer than this (bumper gap, m) ..."""
BLOCK_DV = 2.0
"""... and slower than the limit by more than this (m/s) blocks the ego."""
REASONS = ("open", "no_lane", "too_slow", "speed_now", "beside_now", "on_the_way")


def _leader(road, sim, lane):
    """Bumper gap (m) and speed (m/s) of the nearest vehicle ahead whose centre is in `lane`."""
    ds = road.delta_s(sim.s[0], sim.s)
    others = sim.valid & (jnp.arange(sim.n) != 0)
    m = others & (road.lane_of(sim.d) == lane) & (ds >= 0.0)
    gap = jnp.where(m, ds - 0.5 * (sim.length + sim.length[0]), 1e6)
    j = jnp.argmin(gap)
    return gap[j], jnp.where(gap[j] < 1e6, sim.v[j], 1e6)


def _blocked(road, sim, lane, params):
    """() bool: a leader in `lane` within BLOCK_GAP drives slower than the limit - BLOCK_DV."""
    gap, vl = _leader(road, sim, lane)
    return (gap < BLOCK_GAP) & (vl < params.speed_limit - BLOCK_DV)


@dataclass(frozen=True, eq=False)
class ScriptedPolicy:
    """The `follow` or `overtake` script as a rollout Policy (options mode)."""

    he: HierarchicalEnv
    script: str
    mode: str = "options"

    def act(self, key, hs, obs, params, env_params):
        road, sim = self.he.env.road, hs.sim
        v, lane = sim.v[0], road.lane_of(sim.d[0])
        # longitudinal preference: up to the limit, else hold, else slow down, else brake
        up = v < env_params.speed_limit - 0.5 * self.he.oparams.delta_v
        score = jnp.zeros(6).at[E].set(1.0).at[VD].set(2.0).at[M].set(3.0)
        score = score.at[VI].set(jnp.where(up, 4.0, 0.5))
        if self.script == "overtake":
            go_left = _blocked(road, sim, lane, env_params)
            go_right = (lane > 0) & ~_blocked(road, sim, jnp.maximum(lane - 1, 0), env_params)
            score = score.at[LL].set(jnp.where(go_left, 5.0, 0.0))
            score = score.at[LR].set(jnp.where(go_right & ~go_left, 5.0, 0.0))
        return jnp.argmax(jnp.where(hs.mask, score, -1.0)).astype(jnp.int32)


def lane_change_reasons(he: HierarchicalEnv, hs):
    """Reason index (2,) into REASONS for lane_left and lane_right in `hs` (options mode)."""
    st, sim, op = hs.status, hs.sim, he.oparams
    v, d = sim.v[0], sim.d[0]
    dv_lo, dv_hi, dd_lo, dd_hi = sim.bounds
    tol = 1e-4
    out = []
    for o in (LL, LR):
        step = st.d_t[o] - d
        no_lane = jnp.abs(step) < op.eps_c
        slow = v < op.v_min
        dv = st.v_t[o] - v  # inside the bounds by construction since targets clip it
        speed_now = (dv > dv_hi + tol) | (dv < dv_lo - tol)
        beside_now = (step < dd_lo - tol) | (step > dd_hi + tol)
        reason = jnp.select(
            [st.available[o], no_lane, slow, speed_now, beside_now],
            [0, 1, 2, 3, 4],
            5,
        )
        out.append(reason)
    return jnp.stack(out)


def _runner(he: HierarchicalEnv, script: str, steps: int, gamma: float):
    """jit(vmap(keys, params)) -> per-step rows of the scripted episodes: reward r, its
    discount gamma^t, alive, the ego's collision, lane, v, d, lateral option, and what
    the probe reads in each state acted in (decision state, blocked, lane-change
    reasons, the blocking leader's speed)."""
    road = he.env.road
    policy = ScriptedPolicy(he, script)

    def probe(hs, params):
        pv = hs.active[0]
        decision = (pv < 0) | hs.status.terminates[jnp.maximum(pv, 0)]
        lane = road.lane_of(hs.sim.d[0])
        gap, vl = _leader(road, hs.sim, lane)
        return {
            "decision": decision,
            "blocked": _blocked(road, hs.sim, lane, params) & decision,
            "why": lane_change_reasons(he, hs),
            "lead_v": jnp.where(gap < BLOCK_GAP, vl, jnp.nan),
        }

    def episode(key, params):
        tr = rollout(he, policy, key, steps, params=params, probe=probe)
        return {
            "r": tr.reward,
            "disc": gamma ** jnp.arange(steps, dtype=jnp.float32),
            "alive": tr.alive,
            "term": tr.collision,
            "lane": road.lane_of(tr.d),
            "v": tr.v,
            "d": tr.d,
            "lat": tr.lat,
            "lane_changes": episode_metrics(tr, road, he.env.config.dt, he.env.config.d_max)[
                "lane_changes"
            ],
            **{k: v & tr.alive if v.dtype == bool else v for k, v in tr.probe.items()},
        }

    return jax.jit(jax.vmap(episode, in_axes=(0, None)))


def _summary(rows):
    r, disc, alive = rows["r"], rows["disc"], rows["alive"]
    ret = (r * disc * alive).sum(axis=1)
    return {
        "return_mean": float(ret.mean()),
        "return_min": float(ret.min()),
        "return_max": float(ret.max()),
        "reward_per_step": float((r * alive).sum() / alive.sum()),
        "collisions": int(rows["term"].sum()),
        "lane_changes": int(rows["lane_changes"].sum()),
        "lane_change_option_steps": int(
            (((rows["lat"] == LL) | (rows["lat"] == LR)) & alive).sum()
        ),
        "returns": [float(x) for x in ret],
    }


def _availability(rows):
    """Fractions of decision states by reason, for lane_left and lane_right, all / blocked."""
    out = {}
    for which, sel in (("all", rows["decision"]), ("blocked", rows["blocked"])):
        n = int(sel.sum())
        entry = {"decision_states": n}
        for k, name in enumerate(("lane_left", "lane_right")):
            why = rows["why"][..., k][sel]
            entry[name] = {
                reason: (float((why == i).mean()) if n else None)
                for i, reason in enumerate(REASONS)
            }
        out[which] = entry
    return out


LATERAL_NAMES = ("emergency", "maintain", "lane_left", "lane_right")


def lateral_q(run_dir: Path) -> dict:
    """Q-values (per seed) of the lateral choices e, m, ll, lr at the overtaking benchmark's
    start state, at every evaluated episode of a training run; with which are open there.

    options: Q of the single options e, m, ll, lr; combined: for each lateral option the
    best longitudinal partner (max over O_v); hybrid: Q(s, (mu(s), o_d)).
    """
    from optdrive.options.core import LATERAL
    from optdrive.options.modes import N_LAT
    from optdrive.train.run import load_run_config
    from optdrive.train.trained import TrainedRun

    cfg = load_run_config(run_dir)
    env = Env(dataclasses.replace(cfg.sim, scenario="overtaking"))
    he = HierarchicalEnv(env, cfg.setup)
    obs, hs = he.reset(jax.random.PRNGKey(0), env.default_params)
    mask = np.asarray(he.action_mask(hs))
    episodes = sorted(int(p.stem[2:]) for p in (run_dir / "params").glob("ep*.npz"))
    out = {"setup": cfg.setup, "episodes": episodes, "q": []}
    for ep in episodes:
        run = TrainedRun.load(run_dir, str(ep))
        lrn, ls = run.learner, run.params

        def q_of(ls, lrn=lrn):
            q = lrn.choice_values(ls, obs)
            if cfg.setup == "combined":
                return q.reshape(-1, N_LAT).max(axis=0)  # modes.combined_index
            return q[jnp.asarray(LATERAL)] if cfg.setup == "options" else q

        q = np.asarray(jax.vmap(q_of)(ls))  # (seeds, 4)
        out["q"].append(q.tolist())
    if cfg.setup == "options":
        open_lat = mask[np.asarray(LATERAL)]
    elif cfg.setup == "combined":
        open_lat = mask.reshape(-1, N_LAT).any(axis=0)
    else:
        open_lat = mask
    out["open_at_start"] = dict(zip(LATERAL_NAMES, (bool(x) for x in open_lat), strict=True))
    q = np.asarray(out["q"])  # (evals, seeds, 4)
    others = np.where(np.arange(4) == 2, -np.inf, np.where(open_lat, q, -np.inf)).max(axis=-1)
    out["ll_minus_best_other"] = (q[..., 2] - others).mean(axis=1).tolist()
    return out


class _FirstChoice(LearnerPolicy):
    """A learner's greedy policy, except that in the first state it takes the master
    choice `params[1]` where that is open (policy params: (learner state, choice))."""

    def act(self, key, hs, obs, params, env_params):
        ls, choice = params
        a_cont, a_disc = self.learner.greedy(ls, obs, hs.mask)
        first = (hs.sim.t == 0) & hs.mask[choice]
        return self.learner.master(a_cont, jnp.where(first, choice, a_disc))


def returns_to_go(reward, gamma: float):
    """G_t = sum_k gamma^k r_{t+k} (..., T) of rewards (..., T) (0 after an episode's end)."""
    out = np.zeros_like(reward, dtype=np.float64)
    acc = np.zeros(reward.shape[:-1])
    for t in range(reward.shape[-1] - 1, -1, -1):
        acc = reward[..., t] + gamma * acc
        out[..., t] = acc
    return out


def critic_against_returns(
    run_dir: Path, episodes: int = 8, steps: int = 1000, horizon: int = 500
) -> dict:
    """Is the critic wrong, or the greedy policy that follows a choice? Per seed of a
    run's final parameters, Q(s0, c) against the Monte-Carlo return of "c first, then
    greedy" for every master choice c open in the first state: at the overtaking
    benchmark's start (deterministic: one episode) and from `episodes` initial states
    of the training traffic; and along greedy episodes of the training traffic the mean
    of V(s_t) - G_t (V the greedy choice's Q) over t < horizon (the rest of the return
    beyond `steps` is at most gamma^(steps - horizon) / (1 - gamma) of it).
    """
    from optdrive.train.trained import TrainedRun

    run = TrainedRun.load(run_dir, "final")
    lrn, gamma = run.learner, run.config.agent.gamma
    policy = _FirstChoice(lrn)
    n = lrn.n_choices
    out = {"setup": run.config.setup, "choices": n, "steps": steps, "horizon": horizon}
    for where, scenario, eps in (("overtaking", "overtaking", 1), ("training", "random", episodes)):
        he = run.env(scenario)
        params = he.default_params

        def one(ls, choice, key, he=he, params=params, eps=eps):
            def probe(hs, p):
                obs = he.env.observe(hs.sim, p)
                return {"q": lrn.choice_values(ls, obs), "mask": hs.mask}

            return rollouts(
                he, policy, key, steps, eps, params=params, policy_params=(ls, choice), probe=probe
            )

        fn = jax.jit(jax.vmap(jax.vmap(one, (None, 0, None)), (0, None, None)))
        tr = jax.device_get(fn(run.params, jnp.arange(n), jax.random.PRNGKey(1)))
        q0, open0 = tr.probe["q"][..., 0, :], tr.probe["mask"][..., 0, :]  # (S, n, E, n)
        g = returns_to_go(tr.reward, gamma)  # (S, n, E, T)
        idx = np.arange(n)
        q_own = q0[:, idx, :, idx].transpose(1, 0, 2)  # (S, n, E): Q(s0, c)
        is_open = open0[:, idx, :, idx].transpose(1, 0, 2)
        with np.errstate(invalid="ignore"):
            cnt = is_open.sum(-1)
            q_mean = np.where(cnt > 0, (q_own * is_open).sum(-1) / np.maximum(cnt, 1), np.nan)
            mc = np.where(cnt > 0, (g[..., 0] * is_open).sum(-1) / np.maximum(cnt, 1), np.nan)
        entry = {
            "open_share": (cnt / eps).tolist(),
            "q": np.round(q_mean, 3).tolist(),
            "mc": np.round(mc, 3).tolist(),
        }
        if where == "training":
            # greedy episodes: the rollouts of a choice that is never open in s0 are the
            # greedy policy's own (its first choice is the greedy one)
            q, mask = tr.probe["q"], tr.probe["mask"]  # (S, n, E, T, n)
            v = np.where(mask, q, -np.inf).max(-1)
            alive = tr.alive[..., :horizon]
            gap = ((v - g)[..., :horizon] * alive).sum((-1, -2)) / alive.sum((-1, -2))
            entry["greedy_v_minus_return"] = np.round(gap.mean(-1), 3).tolist()  # (S,)
        out[where] = entry
    return out


DRIVE_KEYS = ("reward_mean", "speed_mean", "right_lane_share", "lane_changes", "collisions")


def against_idm(run_dir: Path, episodes: int = 6, overtaking_steps: int = 400) -> dict:
    """A run's final policy per seed and the IDM/MOBIL ego on the run's own training
    traffic (the same `episodes` full-length episodes for both), and the policy on the
    overtaking benchmark (an overtake is two lane changes: out and back)."""
    from optdrive.rollout import IDMPolicy, rollouts
    from optdrive.train.trained import TrainedRun

    run = TrainedRun.load(run_dir, "final")
    he, steps = run.env(), run.config.episode_steps
    env = he.env
    key = jax.random.PRNGKey(0)

    def pick(m):
        return {
            k: np.round(np.mean(np.asarray(m[k], np.float64), axis=-1), 3).tolist()
            for k in DRIVE_KEYS
        }

    idm_he = HierarchicalEnv(env, "continuous")
    tr = jax.jit(lambda k: rollouts(idm_he, IDMPolicy(env), k, steps, episodes))(key)
    idm = episode_metrics(tr, env.road, env.config.dt, env.config.d_max)
    return {
        "traffic": run.config.traffic,
        "episodes": episodes,
        "learned_on_training_traffic": pick(run.evaluate(episodes=episodes, steps=steps)),
        "idm_on_training_traffic": pick({k: np.asarray(v)[None] for k, v in idm.items()}),
        "learned_on_overtaking": pick(
            run.evaluate("overtaking", episodes=4, steps=overtaking_steps)
        ),
    }


def lane_changes_in_training(run_dir: Path) -> dict:
    """Per seed: lane changes started by exploring / greedy choices and completed, over
    the whole run and in its last third (from episodes.csv)."""
    from optdrive.train.logs import read_csv

    rows = read_csv(run_dir / "episodes.csv")
    if not rows or "lc_started_greedy" not in rows[0]:
        raise ValueError(f"{run_dir}: episodes.csv has no lane-change counts (older run)")
    last = max(int(r["episode"]) for r in rows)
    out = {}
    for r in rows:
        s = out.setdefault(str(int(r["seed"])), {"all": [0, 0, 0], "last_third": [0, 0, 0]})
        vals = [int(r[k]) for k in ("lc_started_explore", "lc_started_greedy", "lc_completed")]
        parts = ["all"] + (["last_third"] if int(r["episode"]) > 2 * last / 3 else [])
        for part in parts:
            s[part] = [a + b for a, b in zip(s[part], vals, strict=True)]
    return {"columns": ["started_explore", "started_greedy", "completed"], "seeds": out}


@dataclass
class Diagnose:
    """Measure why the option policies do not overtake (see the module docstring)."""

    out: Path = Path("runs/diagnosis")
    """Output folder: diagnosis.json and diagnosis.md."""
    densities: tuple[float, ...] = (1.0, 3.0, 5.0, 8.0, 12.0, 16.0)
    """Densities (vehicles / km / lane) of the availability counts (the paper's tests)."""
    train_density_min: float = 3.0
    train_density_max: float = 8.0
    """The paper budget's training traffic (TrainConfig defaults)."""
    traffic: str = "varied"
    """Traffic mix of the training states (sections 1 and 3; TrainConfig's default)."""
    episodes: int = 16
    """Episodes per density and per script."""
    steps: int = 1000
    """Steps per episode from sampled states (gamma^1000 ~ 4e-5: the return is complete)."""
    overtaking_steps: int = 400
    """Steps of the overtaking benchmark (the reproduction's)."""
    gamma: float = 0.99
    seed: int = 0
    runs: tuple[Path, ...] = ()
    """Training unit folders to read lane changes and Q-values from (section 4)."""
    runs_only: bool = False
    """Measure the training runs and shipped policies only (sections 4-6), not the scripted
    drivers, availability and traffic (sections 1-3, which do not depend on them)."""
    pretrained: tuple[str, ...] = ()
    """Shipped policies (setups) to measure at blocked states (section 6)."""
    blocked_densities: tuple[float, ...] = (8.0,)
    """Densities (vehicles / km / lane) of section 6."""
    blocked_episodes: int = 32
    """Episodes per density in section 6 (each gives at most one forced state)."""
    blocked_after: int = 300
    """Section 6 forces the lane change at the first qualifying state after this step."""


def traffic_speeds(road: str, params: EnvParams, n: int, key, samples: int = 256) -> dict:
    """Desired speeds of the traffic drawn at reset: share of each kind, and how far below
    the limit the slow drivers want to go."""
    env = Env(SimConfig(road=road, n_vehicles=n), params)
    keys = jax.random.split(key, samples)
    sims = jax.jit(jax.vmap(lambda k: env.reset(k, params)[1]))(keys)
    valid = np.asarray(sims.valid)[:, 1:]
    kind = np.asarray(sims.kind)[:, 1:][valid]
    v_des = np.asarray(sims.v_des)[:, 1:][valid]
    below = params.speed_limit - v_des
    names = {IDM: "idm", RULE_SLOW: "rule_slow", RULE_NORMAL: "rule_normal", RULE_FAST: "rule_fast"}
    return {
        "share": {names[k]: float((kind == k).mean()) for k in names},
        "below_limit_max": float(below.max()),
        "share_below_limit_by_5": float((below > 5.0).mean()),
        "share_below_limit_by_10": float((below >= 10.0).mean()),
        "slow_drivers_below_limit": [
            float(np.min(below[kind == RULE_SLOW])),
            float(np.max(below[kind == RULE_SLOW])),
        ],
    }


class ChoiceAt(LearnerPolicy):
    """A learner's greedy policy, except at step `t_force` of the episode, where it takes
    its best open choice among `allowed` (policy params: (learner state, t_force, allowed
    (n,) bool over the setup's choices, e.g. those whose lateral part is lane_left));
    t_force = -1, or no allowed choice open at t_force: greedy throughout."""

    def act(self, key, hs, obs, params, env_params):
        ls, t_force, allowed = params
        a_cont, a_disc = self.learner.greedy(ls, obs, hs.mask)
        f_cont, f_disc = self.learner.greedy(ls, obs, hs.mask & allowed)
        force = (hs.sim.t == t_force) & jnp.any(hs.mask & allowed)
        return self.learner.master(
            jnp.where(force, f_cont, a_cont), jnp.where(force, f_disc, a_disc)
        )


def blocked_lane_left(
    run,
    density: float,
    episodes: int,
    after: int,
    steps: int,
    key,
    window: int = 2000,
    left_free: bool = False,
) -> dict:
    """Section 6 for one loaded seed of `run` at `density` (see the module docstring).

    A qualifying state: the ego's centre in the right lane (0), a leader in it within
    BLOCK_GAP slower than the limit by more than BLOCK_DV, a lane-left choice open and no
    lane change running; with `left_free`, also no such leader in the lane to the left
    (where overtaking can pay). Each episode runs after + window + steps steps; its
    forced state is its first qualifying one in [after, after + window)."""
    from optdrive.options.modes import get_mode

    lrn, gamma = run.learner, run.config.agent.gamma
    he = run.env("random", density=density)
    params = he.default_params
    road = he.env.road
    names = get_mode(run.config.setup).choice_names
    is_ll = jnp.asarray([n.endswith("lane_left") for n in names])
    ls = run.seed_params()
    total = after + window + steps
    policy = ChoiceAt(lrn)

    def probe(hs, p):
        obs = he.env.observe(hs.sim, p)
        q = lrn.choice_values(ls, obs)
        _, greedy = lrn.greedy(ls, obs, hs.mask)
        _, ll = lrn.greedy(ls, obs, hs.mask & is_ll)
        changing = jnp.any((hs.active == LL) | (hs.active == LR))
        in_right = road.lane_of(hs.sim.d[0]) == 0
        qual = in_right & _blocked(road, hs.sim, 0, p) & jnp.any(hs.mask & is_ll) & ~changing
        if left_free:
            qual &= ~_blocked(road, hs.sim, 1, p)
        gap0, v0 = _leader(road, hs.sim, 0)
        gap1, v1 = _leader(road, hs.sim, 1)
        return {
            "qualifies": qual,
            "greedy_ll": is_ll[greedy],
            "q_gap": q[ll] - q[greedy],
            "decision": jnp.sum(hs.mask) > 1,
            "traffic": jnp.stack([hs.sim.v[0], v0, gap0, v1, gap1]),
        }

    def one(k, t_force):
        return rollout(
            he, policy, k, total, params=params, policy_params=(ls, t_force, is_ll), probe=probe
        )

    fn = jax.jit(jax.vmap(one))
    keys = jax.random.split(key, episodes)
    g = jax.device_get(fn(keys, jnp.full(episodes, -1, jnp.int32)))  # greedy throughout
    qual = np.asarray(g.probe["qualifies"], bool)  # (E, T)
    t = np.arange(total)
    in_window = qual & (t >= after) & (t < after + window)
    has = in_window.any(1)
    t_force = np.where(has, in_window.argmax(1), -1).astype(np.int32)
    f = jax.device_get(fn(keys, jnp.asarray(t_force)))
    gg, gf = returns_to_go(g.reward, gamma), returns_to_go(f.reward, gamma)
    e = np.flatnonzero(has)
    tf = t_force[e]
    greedy_ll = np.asarray(g.probe["greedy_ll"], bool)
    q_gap = np.asarray(g.probe["q_gap"], np.float64)
    alive = np.asarray(g.alive, bool)
    counted = qual & alive
    mc = gf[e, tf] - gg[e, tf]
    q_at = q_gap[e, tf]
    already = greedy_ll[e, tf]  # greedy takes lane left there itself: no difference
    traffic = np.asarray(g.probe["traffic"], np.float64)[e, tf]  # (F, 5)

    def window_metrics(tr):
        """Over the `steps` steps from each forced state: the reward split by term, mean
        speed, right-lane share and completed lane changes."""
        tr = jax.tree_util.tree_map(lambda x: np.asarray(x)[e], tr)
        w = (t[None] >= tf[:, None]) & (t[None] < tf[:, None] + steps) & np.asarray(tr.alive)
        tr = tr.replace(alive=w)
        costs = {k: np.asarray(v) for k, v in reward_costs(tr, road, params).items()}
        n = np.maximum(w.sum(-1), 1)
        lc = lane_change_steps(tr.d, w, np.asarray(tr.first), road, he.env.config.dt)
        # the same terms gamma-discounted from the forced state (what the learner weighs):
        # sum_k gamma^k w_i p_i / sum(w) over the window, on steps without a collision
        disc = np.where(w, gamma ** np.maximum(t[None] - tf[:, None], 0), 0.0)
        ok = disc * ~np.asarray(tr.collision, bool)
        pen = trace_penalties(tr, road, params)
        share = penalty_weights(params)
        discounted = {
            f"discounted_{c}": (ok * float(share[k]) * np.asarray(pen[k])).sum(-1)
            for c, k in zip(COSTS[:4], PENALTIES, strict=True)
        }
        # the same steps scored under the other keep-right rule (the traffic and the
        # driving are this policy's; only the right-lane term changes)
        other = params.replace(keep_right_rule=1.0 - params.keep_right_rule)
        p_other = np.asarray(trace_penalties(tr, road, other)["p_r"])
        rescored = {
            "other_rule_cost_right": np.asarray(reward_costs(tr, road, other)["cost_right"]),
            "other_rule_discounted_cost_right": (ok * float(share["p_r"]) * p_other).sum(-1),
        }
        return (
            costs
            | discounted
            | rescored
            | {
                "reward_mean": (np.asarray(tr.reward) * w).sum(-1) / n,
                "speed_mean": (np.asarray(tr.v) * w).sum(-1) / n,
                "right_lane_share": ((np.asarray(road.lane_of(tr.d)) == 0) & w).sum(-1) / n,
                "lane_changes": (np.asarray(lc["completed"]) & w).sum(-1),
            }
        )

    wg, wf = window_metrics(g), window_metrics(f)
    return {
        "setup": run.config.setup,
        "density": density,
        "keep_right_rule": float(params.keep_right_rule),
        "left_free": left_free,
        "episodes": episodes,
        "qualifying_share_of_decisions": float(
            counted.sum() / max((np.asarray(g.probe["decision"], bool) & alive).sum(), 1)
        ),
        "greedy_takes_lane_left": float(greedy_ll[counted].mean()) if counted.any() else None,
        "forced_states": int(e.size),
        "greedy_takes_it_at_forced": int(already.sum()),
        "q_minus_greedy": [float(x) for x in q_at],
        "mc_minus_greedy": [float(x) for x in mc],
        "traffic_at_forced": {
            k: traffic[:, i].tolist()
            for i, k in enumerate(("v_ego", "lead_v", "lead_gap", "left_lead_v", "left_lead_gap"))
        },
        "window_greedy": {k: v.tolist() for k, v in wg.items()},
        "window_forced": {k: v.tolist() for k, v in wf.items()},
        "forced_collisions": int(np.asarray(f.collision).sum()),
        "greedy_collisions": int(np.asarray(g.collision).sum()),
    }


def _run_section(r: Path) -> dict:
    return {
        "lane_changes": lane_changes_in_training(r),
        "lateral_q": lateral_q(r),
        "against_idm": against_idm(r),
        "critic_against_returns": critic_against_returns(r),
    }


def run(cfg: Diagnose) -> dict:
    key = jax.random.PRNGKey(cfg.seed)
    k_ot, k_train, k_dens, k_traffic = jax.random.split(key, 4)

    def plain(v):
        return (
            [plain(x) for x in v]
            if isinstance(v, tuple | list)
            else (str(v) if isinstance(v, Path) else v)
        )

    result = {"config": {k: plain(v) for k, v in vars(cfg).items()}}
    if cfg.pretrained:
        from optdrive.train.pretrained import load_pretrained

        k_blocked = jax.random.fold_in(key, 6)
        result["blocked"] = [
            blocked_lane_left(
                load_pretrained(s),
                x,
                cfg.blocked_episodes,
                cfg.blocked_after,
                cfg.steps,
                k_blocked,
                left_free=free,
            )
            for s in cfg.pretrained
            for x in cfg.blocked_densities
            for free in (False, True)
        ]
    if cfg.runs_only:
        result["runs"] = {str(r): _run_section(r) for r in cfg.runs}
        return result

    # 1a. the overtaking benchmark
    ot_env = Env(SimConfig(scenario="overtaking", n_vehicles=4))
    he = HierarchicalEnv(ot_env, "options")
    keys = jax.random.split(k_ot, 4)
    result["overtaking"] = {}
    for script in ("follow", "overtake"):
        rows = jax.device_get(
            _runner(he, script, cfg.overtaking_steps, cfg.gamma)(keys, ot_env.default_params)
        )
        s = _summary(rows)
        s["passed_and_returned"] = bool(
            (rows["lane"][:, :].max(axis=1) > 0).all() and (rows["lane"][:, -1] == 0).all()
        )
        s["v_min"] = float(rows["v"].min())
        result["overtaking"][script] = s

    # 1b. from states of the training traffic, 2. availability, 3. traffic met
    dmax = max(max(cfg.densities), cfg.train_density_max)
    n = max_vehicles_for_density(SimConfig(), dmax)
    env = Env(SimConfig(n_vehicles=n), EnvParams(density_min=0.0, density_max=dmax))
    he = HierarchicalEnv(env, "options")
    base = env.default_params
    train_params = traffic_mix(
        base.replace(density_min=cfg.train_density_min, density_max=cfg.train_density_max),
        cfg.traffic,
    )
    keys = jax.random.split(k_train, cfg.episodes)
    runners = {s: _runner(he, s, cfg.steps, cfg.gamma) for s in ("follow", "overtake")}
    result["training_states"] = {}
    for script in ("follow", "overtake"):
        rows = jax.device_get(runners[script](keys, train_params))
        s = _summary(rows)
        lead = rows["lead_v"]
        s["steps_behind_leader_below_limit_by_5"] = float(
            np.nanmean(np.where(np.isnan(lead), 0.0, lead < base.speed_limit - 5.0))
        )
        s["steps_behind_leader_below_limit_by_10"] = float(
            np.nanmean(np.where(np.isnan(lead), 0.0, lead <= base.speed_limit - 10.0))
        )
        s["availability"] = _availability(rows)
        result["training_states"][script] = s
    f, o = (np.asarray(result["training_states"][k]["returns"]) for k in ("follow", "overtake"))
    result["training_states"]["overtake_minus_follow"] = {
        "mean": float((o - f).mean()),
        "share_of_episodes_where_overtaking_pays": float((o > f + 1e-6).mean()),
    }

    result["densities"] = {}
    keys = jax.random.split(k_dens, cfg.episodes)
    for x in cfg.densities:
        p = traffic_mix(base.replace(density_min=x, density_max=x), cfg.traffic)
        rows = jax.device_get(runners["follow"](keys, p))
        rows_o = jax.device_get(runners["overtake"](keys, p))
        result["densities"][str(x)] = {
            "follow": {k: v for k, v in _summary(rows).items() if k != "returns"},
            "overtake": {k: v for k, v in _summary(rows_o).items() if k != "returns"},
            "availability_following": _availability(rows),
        }

    result["runs"] = {str(r): _run_section(r) for r in cfg.runs}
    result["traffic"] = {
        "training": traffic_speeds("circuit", train_params, n, k_traffic),
        "overtaking_benchmark_slow_car_below_limit": float(base.speed_limit - 20.0),
    }
    return result


def _pct(x) -> str:
    return "-" if x is None else f"{100 * x:.0f} %"


def critic_markdown(c: dict) -> list[str]:
    """Section 5 of one run: Q(s0, c) against "c first, then greedy" (mean over seeds)."""
    from optdrive.options.modes import get_mode

    names = get_mode(c["setup"]).choice_names
    ln = ["", "Critic against Monte-Carlo returns (final policy, mean over seeds; "]
    ln[-1] += f"gamma-discounted over {c['steps']} steps): Q(s0, c) and the return of "
    ln[-1] += "c first, then greedy, for each choice c open in the first state:"
    for where in ("overtaking", "training"):
        e = c[where]
        q, mc, share = (np.asarray(e[k], np.float64) for k in ("q", "mc", "open_share"))
        what = "overtaking benchmark start" if where == "overtaking" else "training traffic"
        ln += ["", f"*{where}* ({what}):", ""]
        ln += ["| choice | open | Q(s0, c) | return | Q - return |", "|---|---|---|---|---|"]
        with warnings.catch_warnings():  # all-NaN columns: choices never open
            warnings.simplefilter("ignore", RuntimeWarning)
            qm, mm, sm = np.nanmean(q, 0), np.nanmean(mc, 0), share.mean(0)
        for i, name in enumerate(names):
            if sm[i] > 0:
                ln.append(
                    f"| {name} | {_pct(sm[i])} | {qm[i]:.2f} | {mm[i]:.2f} | {qm[i] - mm[i]:+.2f} |"
                )
        if "greedy_v_minus_return" in e:
            gaps = ", ".join(f"{x:+.2f}" for x in e["greedy_v_minus_return"])
            ln += ["", f"Along greedy episodes, mean V(s_t) - G_t per seed: {gaps}"]
    return ln


def write_markdown(res: dict, path: Path) -> None:
    ln = ["# Diagnosis: why the option policies do not overtake", ""]
    ln += ["`python -m research.diagnose`; every number is in diagnosis.json.", ""]
    if "overtaking" in res:
        ln += _scripted_markdown(res)
    for r, e in res.get("runs", {}).items():
        ln += _run_markdown(r, e)
    if res.get("blocked"):
        ln += blocked_markdown(res["blocked"], res["config"]["steps"])
    path.write_text("\n".join(ln) + "\n")


def blocked_markdown(rows: list[dict], steps: int) -> list[str]:
    """Section 6: the shipped policies at blocked states, forced lane left against greedy."""
    ln = ["", "## 6. Blocked in the right lane: lane left there, or the greedy choice", ""]
    ln += [
        "Per shipped policy and density: qualifying states (ego in the right lane behind a "
        f"leader within {BLOCK_GAP:g} m driving more than {BLOCK_DV:g} m/s below the limit, a "
        "lane-left choice open, no lane change running; *left free*: no such leader in the "
        "left lane either) as a share of all decision states, and how often the greedy "
        "policy takes lane left in them. At the first qualifying state of each episode "
        "(forced): Q(lane left) - Q(greedy choice); the Monte-Carlo return of lane left "
        "there, then greedy, minus the greedy policy's own (gamma-discounted); and over the "
        f"next {steps} steps undiscounted, forced minus greedy: reward per step and the "
        "reward terms that differ most (+: reward gained), mean speed (m/s); last, the same "
        "terms gamma-discounted from the forced state (their sum is the discounted return "
        "gap over the window). Means over the forced states; in brackets the share of them "
        "where the difference is > 0. *Other rule*: the discounted return gap and the reward "
        "per step gap of the same steps scored under the other keep-right rule "
        "(EnvParams.keep_right_rule; only the right-lane term changes, the driving is the "
        "policy's own).",
        "",
        "| policy @ density (rule) | left free | qualifying | greedy takes lane left | "
        "forced | Q gap | discounted return gap | reward / step gap | by term | speed gap | "
        "discounted, by term | other rule: discounted return gap, reward / step gap |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        q, mc = np.asarray(r["q_minus_greedy"]), np.asarray(r["mc_minus_greedy"])
        wf, wg = r["window_forced"], r["window_greedy"]

        def gap(k, wf=wf, wg=wg):
            return np.asarray(wf[k], np.float64) - np.asarray(wg[k], np.float64)

        def largest(prefix, digits, gap=gap, wf=wf):
            """The three reward terms (keys `prefix`*) differing most: reward gained."""
            terms = [(-gap(k).mean(), k.removeprefix(prefix)) for k in wf if k.startswith(prefix)]
            terms.sort(key=lambda x: -abs(x[0]))
            return ", ".join(f"{k} {x:+.{digits}f}" for x, k in terms[:3])

        rew = gap("reward_mean")
        by, dby = largest("cost_", 3), largest("discounted_cost_", 2)
        n = max(len(mc), 1)
        g_ll = r["greedy_takes_lane_left"]
        if "other_rule_cost_right" in wf:  # reward = 1 - costs: swap the right-lane cost
            mc_o = mc + gap("discounted_cost_right") - gap("other_rule_discounted_cost_right")
            rew_o = rew + gap("cost_right") - gap("other_rule_cost_right")
            other = (
                f"{mc_o.mean():+.2f} ({_pct((mc_o > 0).sum() / n)}), "
                f"{rew_o.mean():+.4f} ({_pct((rew_o > 0).sum() / n)})"
            )
        else:  # written before the rule existed
            other = "-"
        ln.append(
            f"| {r['setup']} @ {r['density']:g} ({r.get('keep_right_rule', 0.0):g}) | "
            f"{'yes' if r['left_free'] else 'no'} | "
            f"{_pct(r['qualifying_share_of_decisions'])} | {_pct(g_ll)} | "
            f"{r['forced_states']} | {q.mean():+.2f} | {mc.mean():+.2f} "
            f"({_pct((mc > 0).sum() / n)}) | {rew.mean():+.4f} ({_pct((rew > 0).sum() / n)}) | "
            f"{by} | {gap('speed_mean').mean():+.2f} | {dby} | {other} |"
        )
    return ln


def _scripted_markdown(res: dict) -> list[str]:
    ln = ["## 1. Scripted option sequences (options mode), return with gamma = 0.99", ""]
    ln += [
        "| where | script | return | reward / step | lane changes | lane-change option steps "
        "| collisions |"
    ]
    ln += ["|---|---|---|---|---|---|---|"]
    for where in ("overtaking", "training_states"):
        for s in ("follow", "overtake"):
            r = res[where][s]
            ln.append(
                f"| {where} | {s} | {r['return_mean']:.2f} | {r['reward_per_step']:.3f} "
                f"| {r['lane_changes']} | {r['lane_change_option_steps']} | {r['collisions']} |"
            )
    g = res["training_states"]["overtake_minus_follow"]
    ln += [
        "",
        f"From training states, overtake - follow: {g['mean']:+.3f} on average; overtaking "
        f"pays in {_pct(g['share_of_episodes_where_overtaking_pays'])} of the episodes.",
        "",
    ]
    ln += ["## 2. Lane changes open at decision states (following script)", ""]
    ln += ["| density | states | blocked | lane_left open: all / blocked | blocked, why not |"]
    ln += ["|---|---|---|---|---|"]
    for x, e in res["densities"].items():
        a = e["availability_following"]
        al, bl = a["all"]["lane_left"], a["blocked"]["lane_left"]
        nb = a["blocked"]["decision_states"]
        why = ", ".join(f"{k} {_pct(v)}" for k, v in bl.items() if nb and k != "open" and v)
        ln.append(
            f"| {x} | {a['all']['decision_states']} | {nb} "
            f"| {_pct(al['open'])} / {_pct(bl['open'] if nb else None)} | {why} |"
        )
    t = res["traffic"]["training"]
    fo = res["training_states"]["follow"]
    lo, hi = t["slow_drivers_below_limit"]
    ln += ["", "## 3. Training traffic against the tests", ""]
    ln += ["- kinds drawn: " + ", ".join(f"{k} {_pct(v)}" for k, v in t["share"].items())]
    ln += [
        f"- slow rule-based drivers want {lo:.1f}-{hi:.1f} m/s below the limit; the "
        f"overtaking benchmark's car drives "
        f"{res['traffic']['overtaking_benchmark_slow_car_below_limit']:.0f} m/s below it",
        f"- traffic wanting > 5 m/s below the limit: {_pct(t['share_below_limit_by_5'])}; "
        f">= 10 m/s below: {_pct(t['share_below_limit_by_10'])}",
        f"- following, steps behind a leader within {BLOCK_GAP:.0f} m driving > 5 m/s below "
        f"the limit: {_pct(fo['steps_behind_leader_below_limit_by_5'])}; >= 10 m/s below: "
        f"{_pct(fo['steps_behind_leader_below_limit_by_10'])}",
    ]
    return ln


def _run_markdown(r: str, e: dict) -> list[str]:
    ln = []
    q = e["lateral_q"]
    ln += ["", f"## 4. Training run `{Path(r).name}` ({q['setup']})", ""]
    ln += ["Lane changes per seed (started by exploring / greedy choices, completed):", ""]
    for seed, s in e["lane_changes"]["seeds"].items():
        a, b = s["all"], s["last_third"]
        ln.append(
            f"- seed {seed}: all episodes {a[0]} / {a[1]} started, {a[2]} completed; "
            f"last third {b[0]} / {b[1]}, {b[2]}"
        )
    opened = ", ".join(k for k, v in q["open_at_start"].items() if v)
    ln += ["", f"Q at the overtaking start state (open there: {opened}), mean over seeds:", ""]
    ln += ["| episode | " + " | ".join(LATERAL_NAMES) + " | lane_left - best other |"]
    ln += ["|---" * 6 + "|"]
    for ep, qs, gap in zip(q["episodes"], q["q"], q["ll_minus_best_other"], strict=True):
        m = np.mean(np.asarray(qs), axis=0)
        ln.append(f"| {ep} | " + " | ".join(f"{x:.2f}" for x in m) + f" | {gap:+.3f} |")
    a = e["against_idm"]
    ln += ["", f"Final policy (per seed) against IDM/MOBIL, traffic mix `{a['traffic']}`:", ""]
    ln += ["| driver, where | " + " | ".join(DRIVE_KEYS) + " |", "|---" * 6 + "|"]
    for name, label in (
        ("learned_on_training_traffic", "learned, training traffic"),
        ("idm_on_training_traffic", "IDM/MOBIL, training traffic"),
        ("learned_on_overtaking", "learned, overtaking benchmark"),
    ):
        ln.append(f"| {label} | " + " | ".join(str(a[name][k]) for k in DRIVE_KEYS) + " |")
    if "critic_against_returns" in e:
        ln += critic_markdown(e["critic_against_returns"])
    return ln


def main(argv=None) -> dict:
    cfg = tyro.cli(Diagnose, args=argv)
    res = run(cfg)
    cfg.out.mkdir(parents=True, exist_ok=True)
    tmp = cfg.out / "diagnosis.json.tmp"
    tmp.write_text(json.dumps(res, indent=1))
    tmp.replace(cfg.out / "diagnosis.json")
    write_markdown(res, cfg.out / "diagnosis.md")
    print((cfg.out / "diagnosis.md").read_text())
    return res


if __name__ == "__main__":
    main()
