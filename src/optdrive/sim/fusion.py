"""`map_in_chunks`: apply a function over the leading axis in a loop of a few chunks.

Why a loop. XLA:CPU fuses an elementwise producer into every consumer that reads it, and
into a batched consumer once per batch element: values made earlier in the same step are
then recomputed, not read. A loop boundary stops that, because XLA computes a loop's
inputs once. One chunk is no boundary (XLA inlines a one-trip loop), so `chunks` must be
at least 2 to have the effect. Measured cases: Safe's target states (`options.core.safe`)
and the traffic's lane decision (`sim.traffic`); docs/results/README.md, "Safe's target
states". Measure in the compiled step (docs/results/bench/), not in isolation.
"""

from __future__ import annotations

import jax


def map_in_chunks(fn, xs, chunks: int = 2):
    """`fn` over the leading axis (length n) of the pytree `xs`, as `chunks` (static) loop
    iterations of ceil(n / chunks) elements each (the last may be shorter). Results are
    those of `jax.vmap(fn)(xs)`."""
    n = jax.tree_util.tree_leaves(xs)[0].shape[0]
    return jax.lax.map(fn, xs, batch_size=-(-n // chunks))
