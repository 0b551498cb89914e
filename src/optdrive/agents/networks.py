"""Networks of the paper's learners (flax.linen), sizes from Table 2.

- `Critic`: q(s, a) for a continuous action a, hidden 64 x 32, one output (TD3).
- `QNetwork`: q(s, .) with one output per discrete choice, hidden 64 x 32 (options DQN).
- `HybridCritic`: q(s, (a_v, .)) with the continuous a_v as input and one output per lateral
  option, hidden 64 x 32 (P-DQN).
- `Actor`: mu(s) in [-1, 1]^k (tanh), hidden 32 x 16 x 8.
Twin critics are two parameter sets of one module (`init_twins`, `apply_twins`).
Every Dense layer multiplies through `dense_dot`, whose weight gradient is computed in a
form XLA:CPU runs fast (see there).
"""

from __future__ import annotations

from collections.abc import Sequence

import flax.linen as nn
import jax
import jax.numpy as jnp

CRITIC_HIDDEN = (64, 32)
ACTOR_HIDDEN = (32, 16, 8)


@jax.custom_vjp
def _matmul(x, w):
    return x @ w


def _matmul_fwd(x, w):
    return x @ w, (x, w)


def _matmul_bwd(res, g):
    # The weight gradient x^T g contracts the batch rows of both operands; XLA:CPU sends
    # that "transposed-lhs" dot to a slow generic kernel (2-5x slower than a plain matmul
    # on these small layers). Transposing x first, behind a barrier that stops XLA from
    # folding the transpose back into the dot, makes it a plain matmul.
    x, w = res
    x2, g2 = x.reshape(-1, x.shape[-1]), g.reshape(-1, g.shape[-1])
    xt = jax.lax.optimization_barrier(x2.T)
    return g @ w.T, xt @ g2


_matmul.defvjp(_matmul_fwd, _matmul_bwd)


def dense_dot(lhs, rhs, dimension_numbers, precision=None, preferred_element_type=None):
    """`lax.dot_general` of a Dense layer, (..., I) x (I, N) -> (..., N), with the weight
    gradient computed as a plain matmul (`_matmul_bwd`). Same values as the default."""
    (lc, rc), (lb, rb) = dimension_numbers
    if lc != (lhs.ndim - 1,) or rc != (0,) or lb or rb:
        raise ValueError(f"dense_dot: unsupported dimension_numbers {dimension_numbers}")
    return _matmul(lhs, rhs)


class MLP(nn.Module):
    """ReLU hidden layers, linear output layer of size `out`."""

    hidden: Sequence[int]
    out: int

    @nn.compact
    def __call__(self, x):
        for h in self.hidden:
            x = nn.relu(nn.Dense(h, dot_general=dense_dot)(x))
        return nn.Dense(self.out, dot_general=dense_dot)(x)


class Critic(nn.Module):
    """q(s, a): obs (..., O) and action (..., A) -> (...,)."""

    hidden: Sequence[int] = CRITIC_HIDDEN

    @nn.compact
    def __call__(self, obs, action):
        x = jnp.concatenate([obs, action], axis=-1)
        return MLP(self.hidden, 1)(x)[..., 0]


class QNetwork(nn.Module):
    """q(s, .): obs (..., O) -> (..., n) for n discrete choices."""

    n: int
    hidden: Sequence[int] = CRITIC_HIDDEN

    @nn.compact
    def __call__(self, obs):
        return MLP(self.hidden, self.n)(obs)


class HybridCritic(nn.Module):
    """q(s, (a_v, .)): obs (..., O) and continuous a_v (..., C) -> (..., n) per option."""

    n: int
    hidden: Sequence[int] = CRITIC_HIDDEN

    @nn.compact
    def __call__(self, obs, a_cont):
        return MLP(self.hidden, self.n)(jnp.concatenate([obs, a_cont], axis=-1))


class Actor(nn.Module):
    """mu(s): obs (..., O) -> (..., k) in [-1, 1]."""

    k: int
    hidden: Sequence[int] = ACTOR_HIDDEN

    @nn.compact
    def __call__(self, obs):
        return jnp.tanh(MLP(self.hidden, self.k)(obs))


def init_twins(module: nn.Module, key, *example):
    """Two independent parameter sets of `module`, stacked on a leading axis of size 2."""
    return jax.vmap(lambda k: module.init(k, *example))(jax.random.split(key, 2))


def apply_twins(module: nn.Module, params, *args):
    """Both twins' outputs, stacked: (2, ...)."""
    return jax.vmap(lambda p: module.apply(p, *args))(params)
