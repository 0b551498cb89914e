"""PPO compiled end to end on optdrive's functional JAX env (PureJaxRL style), scored on
the benchmark.

    python examples/ppo_jax.py                       # OUT/params.msgpack, then the smoke table
    python examples/ppo_jax.py --timesteps 16384 --out runs/ppo_jax_small --json  # + score.json

The recipe of PureJaxRL (Lu et al. 2022, "Discovered policy optimisation"): the envs are
the pure `optdrive.Env` under vmap (`Env.step_batch`, which also auto-resets), a rollout
of `--steps` steps is a `lax.scan`, and one PPO update (that rollout, GAE, then epochs of
minibatch gradient steps, each a scan) is one jitted function: nothing leaves the device
between the env steps and the gradient steps. A Python loop calls it once per update, to
print progress; the rollout never goes through NumPy.

The continuous mode (the functional env's own action, x in [-1, 1]^2 mapped onto the
safety bounds by sigma_pwl) with a Gaussian policy: it is the one mode the functional Env
steps without the options layer, and a diagonal Gaussian is PPO's standard policy for a
Box action. Samples are clipped to [-1, 1] in the env (their log-probability is that of
the unclipped sample, as in PureJaxRL's continuous PPO). An episode cut by the step limit
is bootstrapped from the value of its last observation (info["final_obs"]); a collision
ends it with value 0. Traffic is the mix the shipped policies trained on.

Then it scores the policy's mean action through `optdrive.benchmark.from_policy`: a JAX
policy, driven inside the benchmark's compiled rollouts like the shipped ones.
OUT/params.msgpack holds the network (flax.serialization.from_bytes into the parameters
of ActorCritic().init). The default budget, 1M steps, trained in 73 s on 2 shared cores
(3 min in all with compilation and scoring): the training reward per step rose from 0.84
to 0.96, and the smoke suite's overall score was 0.926 (the shipped hybrid's: 0.947).
"""

from __future__ import annotations

import argparse
import json
import time
from dataclasses import dataclass
from pathlib import Path
from typing import NamedTuple

import flax.linen as nn
import flax.serialization
import jax
import jax.numpy as jnp
import numpy as np
import optax
from flax.training.train_state import TrainState

import optdrive
from optdrive import EnvParams, benchmark
from optdrive.benchmark.suite import TEST_TRAFFIC
from optdrive.options.modes import get_mode
from optdrive.sim.config import traffic_mix

LOG_STD_INIT = -1.0  # std 0.37 at first: exploration that still keeps to a lane


class ActorCritic(nn.Module):
    """Separate tanh MLPs for the Gaussian's mean and for the value; a learned log-std."""

    hidden: int = 64

    @nn.compact
    def __call__(self, obs):
        def mlp(x):
            for _ in range(2):
                x = nn.Dense(self.hidden, kernel_init=nn.initializers.orthogonal(np.sqrt(2)))(x)
                x = nn.tanh(x)
            return x

        mean = nn.Dense(2, kernel_init=nn.initializers.orthogonal(0.01))(mlp(obs))
        log_std = self.param("log_std", nn.initializers.constant(LOG_STD_INIT), (2,))
        value = nn.Dense(1, kernel_init=nn.initializers.orthogonal(1.0))(mlp(obs))
        return mean, log_std, value[..., 0]


def log_prob(mean, log_std, x):
    z = (x - mean) * jnp.exp(-log_std)
    return jnp.sum(-0.5 * z**2 - log_std - 0.5 * jnp.log(2 * jnp.pi), axis=-1)


class Transition(NamedTuple):
    obs: jax.Array
    action: jax.Array
    log_prob: jax.Array
    value: jax.Array
    reward: jax.Array
    terminated: jax.Array  # a collision: no value after it
    done: jax.Array  # terminated or truncated: the next obs starts another episode
    next_obs: jax.Array  # the obs the step ended in (before any reset): bootstraps truncation


@dataclass(frozen=True)
class Config:
    envs: int = 64
    steps: int = 128  # per env per update
    epochs: int = 5
    minibatches: int = 32  # of 256 transitions at the default 64 x 128
    gamma: float = 0.99
    lam: float = 0.95
    clip: float = 0.2
    vf_coef: float = 0.5
    ent_coef: float = 0.0
    lr: float = 3e-4
    max_grad_norm: float = 0.5


def make_update(env: optdrive.Env, env_params: EnvParams, net: ActorCritic, cfg: Config):
    """update(runner) -> (runner', metrics): one rollout of cfg.steps x cfg.envs and its
    PPO epochs, jitted. runner = (train state, env states, obs, key)."""
    n, b = cfg.steps * cfg.envs, cfg.envs

    def env_step(carry, _):
        ts, states, obs, key = carry
        key, k_act, k_env = jax.random.split(key, 3)
        mean, log_std, value = net.apply(ts.params, obs)
        action = mean + jnp.exp(log_std) * jax.random.normal(k_act, mean.shape)
        keys = jax.random.split(k_env, b)
        nxt, states, r, term, trunc, info = env.step_batch(
            keys, states, jnp.clip(action, -1.0, 1.0), env_params
        )
        tr = Transition(
            obs, action, log_prob(mean, log_std, action), value, r, term, term | trunc,
            info["final_obs"],
        )  # fmt: skip
        return (ts, states, nxt, key), tr

    def loss_fn(params, batch):
        tr, adv, target = batch
        mean, log_std, value = net.apply(params, tr.obs)
        ratio = jnp.exp(log_prob(mean, log_std, tr.action) - tr.log_prob)
        adv = (adv - adv.mean()) / (adv.std() + 1e-8)
        actor = -jnp.minimum(ratio * adv, jnp.clip(ratio, 1 - cfg.clip, 1 + cfg.clip) * adv)
        # no value clipping (SB3's default): returns here are ~1 / (1 - gamma) = 100, and a
        # value moved at most cfg.clip per update from its old estimate learns too slowly
        critic = 0.5 * (value - target) ** 2
        entropy = jnp.sum(log_std + 0.5 * jnp.log(2 * jnp.pi * jnp.e))
        total = actor.mean() + cfg.vf_coef * critic.mean() - cfg.ent_coef * entropy
        return total, (actor.mean(), critic.mean())

    def minibatch_step(ts, batch):
        (_, aux), grads = jax.value_and_grad(loss_fn, has_aux=True)(ts.params, batch)
        return ts.apply_gradients(grads=grads), aux

    def epoch(carry, _):
        ts, data, key = carry
        key, k = jax.random.split(key)
        perm = jax.random.permutation(k, n)
        shuffled = jax.tree_util.tree_map(
            lambda x: x[perm].reshape((cfg.minibatches, -1) + x.shape[1:]), data
        )
        ts, aux = jax.lax.scan(minibatch_step, ts, shuffled)
        return (ts, data, key), aux

    def update(runner):
        (ts, states, obs, key), traj = jax.lax.scan(env_step, runner, None, cfg.steps)
        next_value = net.apply(ts.params, traj.next_obs)[2]

        def gae(adv_next, t):
            tr, v_next = t
            delta = tr.reward + cfg.gamma * (1.0 - tr.terminated) * v_next - tr.value
            adv = delta + cfg.gamma * cfg.lam * (1.0 - tr.done) * adv_next
            return adv, adv

        _, adv = jax.lax.scan(gae, jnp.zeros(b), (traj, next_value), reverse=True)
        data = jax.tree_util.tree_map(
            lambda x: x.reshape((n,) + x.shape[2:]), (traj, adv, adv + traj.value)
        )
        key, k = jax.random.split(key)
        (ts, _, _), (actor, critic) = jax.lax.scan(epoch, (ts, data, k), None, cfg.epochs)
        metrics = {
            "reward": traj.reward.mean(),
            "collisions": traj.terminated.sum(),
            "episodes": traj.done.sum(),
            "actor_loss": actor.mean(),
            "value_loss": critic.mean(),
            "std": jnp.exp(ts.params["params"]["log_std"]).mean(),
        }
        return (ts, states, obs, key), metrics

    return jax.jit(update, donate_argnums=0)


@dataclass(frozen=True)
class MeanPolicy:
    """The trained network's mean action as an optdrive `rollout.Policy` (continuous mode)."""

    net: ActorCritic
    mode = get_mode("continuous")

    def act(self, key, state, obs, params, env_params):
        return jnp.clip(self.net.apply(params, obs)[0], -1.0, 1.0)


def main(argv=None) -> dict:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--timesteps", type=int, default=1_000_000, help="env steps in all")
    p.add_argument("--envs", type=int, default=Config.envs, help="envs under vmap")
    p.add_argument("--steps", type=int, default=Config.steps, help="rollout steps per update")
    p.add_argument("--episode-steps", type=int, default=500, help="training episode length")
    p.add_argument("--out", type=Path, default=Path("runs/ppo_jax"), help="output folder")
    p.add_argument("--suite", default="smoke", help="benchmark suite to score on")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--json", action="store_true", help="also write OUT/score.json")
    args = p.parse_args(argv)
    cfg = Config(envs=args.envs, steps=args.steps)
    if min(args.timesteps, args.envs, args.steps, args.episode_steps) < 1:
        p.error("--timesteps, --envs, --steps and --episode-steps must be >= 1")
    if (cfg.envs * cfg.steps) % cfg.minibatches:
        p.error(f"--envs x --steps must be a multiple of {cfg.minibatches} (the minibatches)")
    updates = max(1, args.timesteps // (cfg.envs * cfg.steps))

    env = optdrive.make()
    env_params = traffic_mix(EnvParams(), TEST_TRAFFIC).replace(max_steps=args.episode_steps)
    net = ActorCritic()
    key, k_net, k_env = jax.random.split(jax.random.PRNGKey(args.seed), 3)
    obs, states = env.reset_batch(jax.random.split(k_env, cfg.envs), env_params)
    tx = optax.chain(optax.clip_by_global_norm(cfg.max_grad_norm), optax.adam(cfg.lr, eps=1e-5))
    ts = TrainState.create(apply_fn=net.apply, params=net.init(k_net, obs[0]), tx=tx)
    update = make_update(env, env_params, net, cfg)

    runner, t0 = (ts, states, obs, key), time.perf_counter()
    for u in range(updates):
        runner, m = update(runner)
        if u == 0 or (u + 1) % max(1, updates // 10) == 0 or u + 1 == updates:
            m = jax.device_get(m)
            print(
                f"update {u + 1:>4}/{updates}  steps {(u + 1) * cfg.envs * cfg.steps:>9,}  "
                f"reward per step {m['reward']:.3f}  collisions {int(m['collisions'])}  "
                f"std {m['std']:.2f}  ({time.perf_counter() - t0:.0f} s)",
                flush=True,
            )
    params = runner[0].params
    args.out.mkdir(parents=True, exist_ok=True)
    path = args.out / "params.msgpack"
    path.write_bytes(flax.serialization.to_bytes(params))
    print(f"trained {updates * cfg.envs * cfg.steps:,} steps in {time.perf_counter() - t0:.0f} s")
    print(f"saved {path}")

    agent = benchmark.from_policy(MeanPolicy(net), params, "ppo_jax", obs_size=env.obs_size)
    result = benchmark.score(agent, args.suite)
    print(benchmark.table(result))
    if args.json:
        (args.out / "score.json").write_text(json.dumps(result, indent=1, allow_nan=False))
        print(f"wrote {args.out / 'score.json'}")
    return result


if __name__ == "__main__":
    main()
