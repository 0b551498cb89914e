"""Networks of the paper's learners (flax.linen), sizes from Table 2.

- `Critic`: q(s, a) for a continuous action a, hidden 64 x 32, one output (TD3).
- `QNetwork`: q(s, .) with one output per discrete choice, hidden 64 x 32 (options DQN).
- `HybridCritic`: q(s, (a_v, .)) with the continuous a_v as input and one output per lateral
  option, hidden 64 x 32 (P-DQN).
- `Actor`: mu(s) in [-1, 1]^k (tanh), hidden 32 x 16 x 8.
Twin critics are two parameter sets of one module, held as a pair (`init_twins`,
`apply_twins`): stacked on a leading axis, XLA:CPU merged the twins' first layers (shared
input) and then copied kernels and transposed activations at every step.
Every Dense layer multiplies through `parts_matmul`, whose gradients are computed in a form
XLA:CPU runs fast (see there).
"""

from __future__ import annotations

import functools
from collections.abc import Sequence

import flax.linen as nn
import jax
import jax.numpy as jnp
import numpy as np

CRITIC_HIDDEN = (64, 32)
ACTOR_HIDDEN = (32, 16, 8)


@functools.partial(jax.custom_vjp, nondiff_argnums=(0,))
def _parts_matmul(widths, parts, w):
    return jnp.concatenate(parts, axis=-1) @ w


def _parts_matmul_fwd(widths, parts, w):
    x = jnp.concatenate(parts, axis=-1)
    return x @ w, (x, w)


def _parts_matmul_bwd(widths, res, g):
    # The weight gradient x^T g contracts the batch rows of both operands; XLA:CPU sends
    # that "transposed-lhs" dot to a slow generic kernel (2-5x slower than a plain matmul
    # on these small layers). Transposing x first, behind a barrier that stops XLA from
    # folding the transpose back into the dot, makes it a plain matmul.
    x, w = res
    x2, g2 = x.reshape(-1, x.shape[-1]), g.reshape(-1, g.shape[-1])
    xt = jax.lax.optimization_barrier(x2.T)
    # One input gradient per part, each from its own rows of w: a part nobody
    # differentiates (the critic's observation) then costs nothing, where the gradient of
    # the concatenation was one (B, O + A) product sliced afterwards.
    ends = [int(e) for e in np.cumsum(widths)]
    d_parts = tuple(g @ w[e - k : e].T for k, e in zip(widths, ends, strict=True))
    return d_parts, xt @ g2


_parts_matmul.defvjp(_parts_matmul_fwd, _parts_matmul_bwd)


def parts_matmul(parts, w):
    """concatenate(parts, -1) @ w for parts (..., I_k) and w (sum I_k, N), with the
    gradients of `_parts_matmul_bwd`. Same values as the plain product."""
    parts = tuple(parts)
    return _parts_matmul(tuple(int(p.shape[-1]) for p in parts), parts, w)


def dense_dot(lhs, rhs, dimension_numbers, precision=None, preferred_element_type=None):
    """`lax.dot_general` of a Dense layer, (..., I) x (I, N) -> (..., N), with the weight
    gradient computed as a plain matmul (`_parts_matmul_bwd`). Same values as the default."""
    (lc, rc), (lb, rb) = dimension_numbers
    if lc != (lhs.ndim - 1,) or rc != (0,) or lb or rb:
        raise ValueError(f"dense_dot: unsupported dimension_numbers {dimension_numbers}")
    return parts_matmul((lhs,), rhs)


class PartsDense(nn.Module):
    """`nn.Dense` on the concatenation of `parts` (..., I_k): the same parameters, initial
    values and outputs, with one input gradient per part (`parts_matmul`)."""

    features: int

    @nn.compact
    def __call__(self, parts):
        width = sum(int(p.shape[-1]) for p in parts)
        # nn.Dense's own initialisers, so the initial values stay Dense's
        kernel = self.param("kernel", nn.linear.default_kernel_init, (width, self.features))
        bias = self.param("bias", nn.initializers.zeros_init(), (self.features,))
        return parts_matmul(parts, kernel) + bias


class MLP(nn.Module):
    """ReLU hidden layers, linear output layer of size `out`, on the concatenation of the
    inputs (the first layer takes them as parts: `PartsDense`)."""

    hidden: Sequence[int]
    out: int

    @nn.compact
    def __call__(self, *parts):
        sizes = (*self.hidden, self.out)
        x = PartsDense(sizes[0], name="Dense_0")(parts)  # the name nn.Dense had
        for i, h in enumerate(sizes[1:], 1):
            x = nn.Dense(h, dot_general=dense_dot, name=f"Dense_{i}")(nn.relu(x))
        return x


class Critic(nn.Module):
    """q(s, a): obs (..., O) and action (..., A) -> (...,)."""

    hidden: Sequence[int] = CRITIC_HIDDEN

    @nn.compact
    def __call__(self, obs, action):
        return MLP(self.hidden, 1)(obs, action)[..., 0]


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
        return MLP(self.hidden, self.n)(obs, a_cont)


class Actor(nn.Module):
    """mu(s): obs (..., O) -> (..., k) in [-1, 1]."""

    k: int
    hidden: Sequence[int] = ACTOR_HIDDEN

    @nn.compact
    def __call__(self, obs):
        return jnp.tanh(MLP(self.hidden, self.k)(obs))


def init_twins(module: nn.Module, key, *example):
    """Two independent parameter sets of `module`, as a pair (tuple)."""
    k1, k2 = jax.random.split(key, 2)
    return (module.init(k1, *example), module.init(k2, *example))


def apply_twins(module: nn.Module, params, *args):
    """Both twins' outputs, stacked: (2, ...)."""
    return jnp.stack([module.apply(p, *args) for p in params])
