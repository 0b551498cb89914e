"""TD targets of the paper's learners (Algorithms 1-3), as pure functions of batches.

Intra-option targets use the mask of open choices in s' given the option(s) active in s
(`next_mask`, the environment's info["action_mask"] after the step): it is O_av(s') where
s' terminates the option and {o} where it does not, so one pruned maximum covers
u(s', o) of Algorithm 1 and all four termination cases of Algorithm 2 (per direction).
"""

from __future__ import annotations

import jax.numpy as jnp

NEG = -1e9


def masked_argmax(q, mask):
    """Index of the largest q (..., n) among mask (..., n) True entries (first on ties;
    0 where no entry is True).

    As the least index attaining the masked maximum: two max-reductions instead of
    `argmax`, whose variadic reduction XLA:CPU runs several times slower.
    """
    qm = jnp.where(mask, q, NEG)
    n = q.shape[-1]
    iota = jnp.arange(n, dtype=jnp.int32)
    hit = qm == jnp.max(qm, axis=-1, keepdims=True)
    return (n - 1 - jnp.max(jnp.where(hit, n - 1 - iota, -1), axis=-1)).astype(jnp.int32)


def pick(q, idx):
    """q[..., idx] for q (..., n) and integer idx (...,).

    A one-hot select-sum rather than a gather: its gradient is elementwise, where a
    gather's is a scatter-add (slow on CPU). Exact: the other terms are selected as 0.
    """
    hot = jnp.arange(q.shape[-1]) == idx[..., None]
    return jnp.sum(jnp.where(hot, q, 0.0), axis=-1)


def clipped_double_option_target(
    q_online_next, q_target_next, next_mask, reward, terminated, gamma
):
    """Target y (B,) of intra-option clipped double DQN, pruned to the open options.

    q_online_next (B, n): q(s', .; theta_1) picks o' = argmax over next_mask;
    q_target_next (2, B, n): both target twins; y = r + gamma (1 - term) min_i q'_i(s', o').
    """
    o_next = masked_argmax(q_online_next, next_mask)
    q_min = jnp.minimum(pick(q_target_next[0], o_next), pick(q_target_next[1], o_next))
    return reward + gamma * (1.0 - terminated.astype(reward.dtype)) * q_min


def td3_target(q_target_next, reward, terminated, gamma):
    """TD3 target from both target critics at (s', mu'(s') + clipped noise): (2, B) -> (B,)."""
    return reward + gamma * (1.0 - terminated.astype(reward.dtype)) * jnp.min(q_target_next, 0)


def smoothness(mu_next, action):
    """Smoothness regulariser of STD3 / Algorithm 3: mean (mu(s') - a)^2 over the batch."""
    return jnp.mean(jnp.sum((mu_next - action) ** 2, axis=-1))


def hybrid_actor_objective(q_online, avail):
    """P-DQN actor loss: -mean over the batch of sum_{o in O_av(s)} q(s, (mu(s), o)).

    q_online (B, n) at (s, mu(s)), avail (B, n) the lateral options available in s.
    """
    return -jnp.mean(jnp.sum(jnp.where(avail, q_online, 0.0), axis=-1))
