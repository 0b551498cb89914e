"""Where a single Gymnasium step's time goes: gym.step against the jitted step it calls
(with the host copy of its packed outputs), same env and state layout. From the repo root:

    taskset -c 1 python docs/results/bench/gym_step_split.py
"""

import time

import gymnasium
import jax
import numpy as np

import optdrive  # noqa
from optdrive import gym as og
from optdrive.bench.sim import full_density_env

env, params = full_density_env(50, "sorted")
g = gymnasium.make("optdrive/Highway-v0", config=env.config, params=params)
g.reset(seed=0)
u = g.unwrapped
reset_fn, step_fn, layout, sdef = og._compiled(u._env, "continuous")
a = np.zeros(2, np.float32)
for _ in range(50):
    g.step(a)
n = 2000
t = time.perf_counter()
for _ in range(n):
    g.step(a)
gym_us = (time.perf_counter() - t) / n * 1e6
# the jitted step alone, same state
key = jax.random.key(1)
obs, state, info = reset_fn(key, params)
leaves = tuple(jax.tree_util.tree_leaves(state))
pl = tuple(jax.tree_util.tree_leaves(params))
aj = jax.device_put(a)
for _ in range(50):
    leaves, packed = step_fn(key, leaves, aj, pl)
packed.block_until_ready()
t = time.perf_counter()
for _ in range(n):
    leaves, packed = step_fn(key, leaves, aj, pl)
    np.asarray(packed)
jit_us = (time.perf_counter() - t) / n * 1e6
print(
    f"gym.step {gym_us:.0f} us; jitted step + host copy {jit_us:.0f} us; "
    f"python side {gym_us - jit_us:.0f} us"
)
