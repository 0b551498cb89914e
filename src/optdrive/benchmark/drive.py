"""The benchmark's episodes, driven two ways into the same traces.

Compiled (`trace_compiled`): a JAX policy drives a group of tasks (one SimConfig, one E
and T) in one jitted program: `rollout.rollouts` from each task's key, vmapped over the
tasks' EnvParams and keys. Callable (`trace_callable`): a NumPy callable steps the task's
E episodes through `HighwayVectorEnv`, reset from the same keys (`rollout.reset_keys`),
and its steps are recorded as the rollout's `Trajectory` (the vector env's info holds
every field it records), so both paths are measured by the one metrics set.

Either way, each task gives a Trajectory (E, T) (NumPy) and, where the mode has a
continuous part and the safety layer is on, a probe of each step acted in:
  x (E, T, C)       the continuous part of the agent's master action (normalised)
  safe (E, T, 4)    the bounds (dv_lo, dv_hi, dd_lo, dd_hi) the step applied (m/s, m)
  phys (E, T, 4)    the bounds of the same state with EnvParams.safety_layer = 0 (the
                    physical limits and the road edges: `Env.with_bounds`)
from which `scoring.reference_change` measures how much the safety layer changed it.
In the compiled path the probe recomputes the policy's action in the state (a fixed key:
exact for deterministic policies, the greedy masters and IDM/MOBIL).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from optdrive.benchmark.agents import Agent
from optdrive.benchmark.suite import Task
from optdrive.gym import check_action
from optdrive.options.hierarchy import HierarchicalEnv, sim_state
from optdrive.rollout import Trajectory, bound_violation, reset_keys, rollouts
from optdrive.runtime import cache_by
from optdrive.sim.env import Env

PROBE_KEY = 0
"""Seed of the key with which the probe recomputes a policy's action."""


def task_params(task: Task, safety: bool):
    """The task's EnvParams with the safety layer on (1) or off (0)."""
    return task.params.replace(safety_layer=1.0 if safety else 0.0)


def _stack(trees):
    return jax.tree_util.tree_map(lambda *xs: jnp.asarray(xs), *trees)


def _host(tree):
    return jax.tree_util.tree_map(np.asarray, jax.device_get(tree))


def probed(agent: Agent, safety: bool) -> bool:
    """Whether the safety layer's change of a continuous part is measured."""
    return safety and agent.mode.cont_dim > 0


def trace_compiled(agent: Agent, group: tuple[Task, ...], safety: bool = True) -> list:
    """[(Trajectory (E, T), probe dict or None)] of each task of `group` (one SimConfig,
    episodes and steps), driven by the agent's JAX policy in one compiled program."""
    t0 = group[0]
    env = Env(t0.config, task_params(t0, safety))
    he = HierarchicalEnv(env, agent.mode)
    policy = agent.make_policy(env)
    params = _stack([task_params(t, safety) for t in group])
    keys = jnp.stack([jax.random.PRNGKey(t.seed) for t in group])
    with_probe = probed(agent, safety)

    def one(p, key, pp):
        probe = _probe(he, policy, pp) if with_probe else None
        return rollouts(
            he, policy, key, t0.steps, t0.episodes, params=p, policy_params=pp, probe=probe
        )

    tr = _host(jax.jit(jax.vmap(one, (0, 0, None)))(params, keys, agent.policy_params))
    out = []
    for i in range(len(group)):
        ti = jax.tree_util.tree_map(lambda a, i=i: a[i], tr)
        out.append((ti.replace(probe=None), ti.probe))
    return out


def _probe(he: HierarchicalEnv, policy, pp):
    def probe(hs, p):
        sim = hs.sim
        obs = he.env.observe(sim, p)
        action = policy.act(jax.random.PRNGKey(PROBE_KEY), hs, obs, pp, p)
        x = he.mode.pair(action)[0]
        phys = he.env.with_bounds(sim, p.replace(safety_layer=0.0)).bounds
        return {"x": x, "safe": sim.bounds, "phys": phys}

    return probe


@cache_by(lambda env: env.config)
def _physical_bounds(env: Env):
    """jit(states (B, ...), params) -> (B, 4): the bounds of each state with the safety
    layer off."""

    def one(state, params):
        return env.with_bounds(sim_state(state), params.replace(safety_layer=0.0)).bounds

    return jax.jit(jax.vmap(one, (0, None)))


def expected_actions(agent: Agent, b: int) -> str:
    m = agent.mode
    cont, disc = f"({b}, {m.cont_dim}) floats in [-1, 1]", f"({b},) ints in [0, {m.n_choices})"
    if not m.discrete:
        return cont
    return disc if m.cont_dim == 0 else f"a tuple ({cont}, {disc})"


def _shape_ok(agent: Agent, a, b: int) -> bool:
    m = agent.mode
    if not m.discrete:
        return np.shape(a) == (b, m.cont_dim)
    if m.cont_dim == 0:
        return np.shape(a) == (b,)
    return (
        isinstance(a, tuple | list)
        and len(a) == 2
        and np.shape(a[0]) == (b, m.cont_dim)
        and (np.shape(a[1]) == (b,))
    )


def _shape_of(a) -> str:
    if isinstance(a, tuple | list):
        return "(" + ", ".join(str(np.shape(x)) for x in a) + ")"
    return str(np.shape(a))


def call_agent(agent: Agent, obs, mask):
    """The agent's actions for obs (B, O) and mask (B, n), checked: a ValueError (one
    line) names a wrong shape or a value outside the action space. Returns (the action as
    given, its stored pair (a_cont (B, C), a_disc (B,)))."""
    b = obs.shape[0]
    a = agent.act(obs, mask) if agent.mode.discrete else agent.act(obs)
    if not _shape_ok(agent, a, b):
        raise ValueError(
            f"agent {agent.name}: returned actions of shape {_shape_of(a)} for {b} envs; "
            f"mode {agent.mode.name!r} needs {expected_actions(agent, b)}"
        )
    try:
        pair = check_action(agent.mode, a, b)
    except ValueError as e:
        raise ValueError(f"agent {agent.name}: {str(e).splitlines()[0]}") from None
    return a, pair


_STEP_KEYS = ("collision", "speed", "offset", "gap", "right_open", "other_collisions")


def trace_callable(agent: Agent, task: Task, safety: bool = True):
    """(Trajectory (E, T), probe dict or None) of the task driven by the agent's NumPy
    callable through the vector env, from the same episode keys as `trace_compiled`."""
    from optdrive.gym_vector import HighwayVectorEnv

    e, steps, mode = task.episodes, task.steps, agent.mode
    params = task_params(task, safety)
    venv = HighwayVectorEnv(e, mode=mode, config=task.config, params=params, devices=1)
    keys = np.asarray(jax.device_get(reset_keys(jax.random.PRNGKey(task.seed), e)), np.uint32)
    obs, _ = venv.reset(seed=task.seed, options={"reset_keys": keys})
    with_probe = probed(agent, safety)
    phys_fn = _physical_bounds(venv.sim) if with_probe else None
    rows: dict[str, list] = {}
    ended = np.zeros(e, bool)
    for _ in range(steps):
        mask = venv.action_masks() if mode.discrete else None
        action, pair = call_agent(agent, obs, mask)
        if with_probe:
            phys = np.asarray(phys_fn(venv.state, venv.params))
        obs, reward, term, trunc, info = venv.step(action)
        done = term | trunc
        step = _step_info(info, done)
        row = {
            "reward": reward.astype(np.float32),
            "alive": ~ended,
            "terminated": term,
            "truncated": trunc,
            "collision": step["collision"].astype(bool),
            "v": step["speed"],
            "d": step["offset"],
            "gap": step["gap"],
            "right_open": step["right_open"].astype(bool),
            "lon": step["active"][:, 0],
            "lat": step["active"][:, 1],
            "reasons": step["reasons"],
            "overridden": step["overridden"],
            "violation": np.asarray(bound_violation(step)),
            "other_collisions": step["other_collisions"].astype(np.int32),
        }
        if with_probe:
            row |= {"x": pair[0], "safe": step["bounds"], "phys": phys}
        for k, v in row.items():
            rows.setdefault(k, []).append(np.asarray(v))
        ended |= done
        if ended.all():
            break
    venv.close()
    return _trajectory(rows, steps, with_probe)


def _step_info(info: dict, done) -> dict:
    """The step's own info per env: final_info where its episode ended (SAME_STEP
    autoreset replaced the rest with the next episode's reset info)."""
    final = info.get("final_info", {})

    def get(k, fill=None):
        if k not in info and k not in final:
            return fill
        v = np.asarray(info[k]) if k in info else np.zeros_like(np.asarray(final[k]))
        if k in final and done.any():
            v = np.where(done.reshape(done.shape + (1,) * (v.ndim - 1)), final[k], v)
        return v

    b = done.shape[0]
    out = {k: get(k) for k in (*_STEP_KEYS, "bounds", "dv", "dd")}
    out["active"] = get("active_options", np.full((b, 2), -1, np.int32)).astype(np.int32)
    out["reasons"] = get("termination_reason", np.zeros((b, 2), np.int32)).astype(np.int32)
    out["overridden"] = get("option_overridden", np.zeros(b, bool)).astype(bool)
    return out


def _trajectory(rows: dict, steps: int, with_probe: bool):
    """Stack the recorded steps into (E, T), the steps after an episode's end as the
    compiled rollout leaves them: not counted (alive False), the state frozen."""
    arr = {k: np.stack(v, axis=1) for k, v in rows.items()}  # (E, t, ...)
    e, t = arr["alive"].shape
    alive = arr["alive"]
    last = np.maximum(alive.sum(1) - 1, 0)  # the step each episode ended at (or t - 1)
    idx = np.minimum(np.arange(steps)[None, :], last[:, None])  # frozen after the end
    counted = np.zeros((e, steps), bool)
    counted[:, :t] = alive

    def frozen(x):
        return np.take_along_axis(x, idx.reshape(idx.shape + (1,) * (x.ndim - 2)), axis=1)

    def zero_after(x):
        x = frozen(x)
        return np.where(counted.reshape(counted.shape + (1,) * (x.ndim - 2)), x, 0)

    first = np.zeros((e, steps), bool)
    first[:, 0] = True
    tr = Trajectory(
        reward=zero_after(arr["reward"]).astype(np.float32),
        alive=counted,
        first=first,
        collision=zero_after(arr["collision"]).astype(bool),
        terminated=zero_after(arr["terminated"]).astype(bool),
        truncated=zero_after(arr["truncated"]).astype(bool),
        v=frozen(arr["v"]).astype(np.float32),
        d=frozen(arr["d"]).astype(np.float32),
        gap=frozen(arr["gap"]).astype(np.float32),
        right_open=frozen(arr["right_open"]).astype(bool),
        lon=frozen(arr["lon"]),
        lat=frozen(arr["lat"]),
        reasons=zero_after(arr["reasons"]),
        overridden=zero_after(arr["overridden"]).astype(bool),
        violation=zero_after(arr["violation"]).astype(bool),
        other_collisions=zero_after(arr["other_collisions"]),
    )
    probe = None
    if with_probe:
        probe = {k: frozen(arr[k]).astype(np.float32) for k in ("x", "safe", "phys")}
    return tr, probe


__all__ = ["call_agent", "probed", "task_params", "trace_callable", "trace_compiled"]
