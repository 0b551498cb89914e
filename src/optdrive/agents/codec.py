"""Pack a transition dict into two contiguous rows: floats (F,) f32 and integers (I,) int32.

Sampling a batch from a large replay buffer is bound by memory latency: one row per
transition costs one random access where one array per field costs one per field
(measured at 1e6 transitions: 8 fields made sampling the largest cost of a gradient
step). Bool vectors of up to 31 entries become one int32 bit field.
"""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np


class Codec:
    """encode(dict of (..., *shape)) -> {"f": (..., F), "i": (..., I)}; decode inverts it."""

    def __init__(self, example: dict):
        self.layout = []  # (name, shape, dtype, row, start, width, bits)
        f = i = 0
        for name, x in example.items():
            x = jnp.asarray(x)
            shape, dt = tuple(x.shape), x.dtype
            if jnp.issubdtype(dt, jnp.floating):
                width = int(np.prod(shape, dtype=int))
                self.layout.append((name, shape, dt, "f", f, width, False))
                f += width
            elif dt == jnp.bool_ and len(shape) == 1:
                if shape[0] > 31:
                    raise ValueError(f"{name}: bool vectors of at most 31 entries, got {shape}")
                self.layout.append((name, shape, dt, "i", i, 1, True))
                i += 1
            elif jnp.issubdtype(dt, jnp.integer) or dt == jnp.bool_:
                if shape != ():
                    raise ValueError(f"{name}: integer fields must be scalars, got {shape}")
                self.layout.append((name, shape, dt, "i", i, 1, False))
                i += 1
            else:
                raise ValueError(f"{name}: unsupported dtype {dt}")
        self.widths = {"f": f, "i": i}

    def example_rows(self) -> dict:
        return {
            "f": jnp.zeros(self.widths["f"], jnp.float32),
            "i": jnp.zeros(self.widths["i"], jnp.int32),
        }

    def encode(self, t: dict) -> dict:
        parts = {"f": [], "i": []}
        for name, shape, _, row, _, width, bits in self.layout:
            x = jnp.asarray(t[name])
            lead = x.shape[: x.ndim - len(shape)]
            if bits:
                w = jnp.left_shift(jnp.int32(1), jnp.arange(shape[0], dtype=jnp.int32))
                parts["i"].append(jnp.sum(jnp.where(x, w, 0), axis=-1, dtype=jnp.int32)[..., None])
            elif row == "f":
                parts["f"].append(x.reshape(lead + (width,)).astype(jnp.float32))
            else:
                parts["i"].append(x.astype(jnp.int32)[..., None])
        return {k: jnp.concatenate(v, axis=-1) for k, v in parts.items()}

    def decode(self, rows: dict) -> dict:
        out = {}
        for name, shape, dt, row, start, width, bits in self.layout:
            x = rows[row][..., start : start + width]
            lead = x.shape[:-1]
            if bits:
                out[name] = ((x >> jnp.arange(shape[0], dtype=jnp.int32)) & 1).astype(bool)
            elif row == "f":
                out[name] = x.reshape(lead + shape).astype(dt)
            else:
                out[name] = x[..., 0].astype(dt)
        return out
