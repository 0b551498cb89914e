"""A uniform replay buffer in pure JAX: a pytree of fixed-size arrays and a write pointer.

Transitions are pytrees (dicts of arrays); the buffer stores each leaf with a leading axis
of size `capacity`. `add` writes a batch (ring buffer), `sample` draws uniformly among the
filled slots. Everything is jittable and vmappable (e.g. one buffer per seed).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
from flax import struct


@struct.dataclass
class Replay:
    data: dict  # leaf (capacity, ...) per transition field
    ptr: jnp.ndarray  # () int32 next slot to write
    size: jnp.ndarray  # () int32 filled slots

    @property
    def capacity(self) -> int:
        return jax.tree_util.tree_leaves(self.data)[0].shape[0]


def init(example: dict, capacity: int) -> Replay:
    """An empty buffer for transitions shaped like `example` (one transition, no batch axis)."""
    if capacity < 1:
        raise ValueError(f"capacity={capacity}: must be >= 1")
    data = jax.tree_util.tree_map(
        lambda x: jnp.zeros((capacity,) + jnp.shape(x), jnp.asarray(x).dtype), example
    )
    return Replay(data, jnp.zeros((), jnp.int32), jnp.zeros((), jnp.int32))


def add(buf: Replay, batch: dict) -> Replay:
    """Write a batch of transitions (leading axis B <= capacity) at the pointer, wrapping."""
    cap = buf.capacity
    b = jax.tree_util.tree_leaves(batch)[0].shape[0]
    idx = buf.ptr + jnp.arange(b, dtype=jnp.int32)
    idx = jnp.where(idx >= cap, idx - cap, idx)  # one wrap at most (b <= cap): no float mod
    data = jax.tree_util.tree_map(lambda d, x: d.at[idx].set(x.astype(d.dtype)), buf.data, batch)
    ptr = buf.ptr + b
    ptr = jnp.where(ptr >= cap, ptr - cap, ptr)
    return Replay(data, ptr.astype(jnp.int32), jnp.minimum(buf.size + b, cap).astype(jnp.int32))


def sample_indices(buf: Replay, key, shape) -> jnp.ndarray:
    """Slots `shape` int32 drawn uniformly (with replacement) among the filled ones."""
    return jax.random.randint(key, shape, 0, jnp.maximum(buf.size, 1))


def take(buf: Replay, idx) -> dict:
    """The transitions at slots `idx` (leading axes idx.shape)."""
    return jax.tree_util.tree_map(lambda d: d[idx], buf.data)


def sample(buf: Replay, key, batch_size: int) -> dict:
    """`batch_size` transitions drawn uniformly (with replacement) among the filled slots."""
    return take(buf, sample_indices(buf, key, (batch_size,)))
