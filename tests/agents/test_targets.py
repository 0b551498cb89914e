"""Targets against plain NumPy references written from the paper's algorithms."""

import jax.numpy as jnp
import numpy as np
import pytest

from optdrive.agents.targets import (
    clipped_double_option_target,
    hybrid_actor_objective,
    masked_argmax,
    pick,
    smoothness,
    td3_target,
)

RNG = np.random.default_rng(0)
GAMMA = 0.99


def test_masked_argmax_never_picks_a_closed_option():
    q = RNG.normal(size=(500, 6))
    mask = RNG.uniform(size=(500, 6)) < 0.4
    mask[:, 0] = True  # the emergency option is always open
    idx = np.asarray(masked_argmax(jnp.asarray(q), jnp.asarray(mask)))
    assert mask[np.arange(500), idx].all()
    ref = np.argmax(np.where(mask, q, -np.inf), axis=1)
    np.testing.assert_array_equal(idx, ref)


def test_masked_argmax_takes_the_first_of_tied_maxima():
    q = RNG.integers(0, 3, size=(500, 16)).astype(np.float32)  # many ties
    mask = RNG.uniform(size=(500, 16)) < 0.5
    mask[:3] = False  # no open choice: index 0, as argmax gives
    idx = np.asarray(masked_argmax(jnp.asarray(q), jnp.asarray(mask)))
    np.testing.assert_array_equal(idx, np.argmax(np.where(mask, q, -1e9), axis=1))
    assert idx.dtype == np.int32


def test_pick_and_its_gradient_equal_indexing():
    import jax

    q = jnp.asarray(RNG.normal(size=(2, 64, 4)), jnp.float32)
    idx = jnp.asarray(RNG.integers(0, 4, size=(64,)))
    np.testing.assert_array_equal(pick(q, idx[None]), np.asarray(q)[:, np.arange(64), idx])
    w = jnp.asarray(RNG.normal(size=(2, 64)), jnp.float32)
    g = jax.grad(lambda q: jnp.sum(w * pick(q, idx[None])))(q)
    ref = jax.grad(lambda q: jnp.sum(w * jnp.take_along_axis(q, idx[None, :, None], -1)[..., 0]))
    np.testing.assert_array_equal(g, ref(q))


def algorithm1_reference(q1, qt, avail_next, terminates, o0, r, term):
    """Algorithm 1 as written: o1 = argmax over O_av(s1) if s1 in T_o0, else o0."""
    y = np.zeros(len(r))
    for b in range(len(r)):
        if terminates[b]:
            cand = [o for o in range(q1.shape[1]) if avail_next[b, o]]
            o1 = max(cand, key=lambda o: q1[b, o])
        else:
            o1 = o0[b]
        y[b] = r[b] + GAMMA * (1 - term[b]) * min(qt[0, b, o1], qt[1, b, o1])
    return y


def test_single_options_target_equals_algorithm_1():
    B, n = 256, 6
    q1, qt = RNG.normal(size=(B, n)), RNG.normal(size=(2, B, n))
    avail = RNG.uniform(size=(B, n)) < 0.5
    avail[:, 0] = True
    o0 = RNG.integers(0, n, B)
    terminates = RNG.uniform(size=B) < 0.5
    r, term = RNG.normal(size=B), RNG.uniform(size=B) < 0.1
    # the env's next mask: O_av(s1) where s1 terminates o0, else {o0}
    next_mask = np.where(terminates[:, None], avail, np.eye(n, dtype=bool)[o0])
    y = clipped_double_option_target(*(jnp.asarray(x) for x in (q1, qt, next_mask, r, term)), GAMMA)
    np.testing.assert_allclose(
        np.asarray(y),
        algorithm1_reference(q1, qt, avail, terminates, o0, r, term),
        rtol=1e-5,
        atol=1e-5,
    )


def algorithm2_reference(q1, qt, av_v, av_d, t_v, t_d, ov0, od0, r, term):
    """Algorithm 2's four cases; q over pairs indexed 4 * i_v + i_d."""
    y = np.zeros(len(r))
    for b in range(len(r)):

        def q(iv, id_, b=b):
            return q1[b, 4 * iv + id_]

        if t_v[b] and t_d[b]:
            pairs = [(i, j) for i in range(4) for j in range(4) if av_v[b, i] and av_d[b, j]]
            iv, id_ = max(pairs, key=lambda p: q(*p))
        elif t_v[b]:
            id_ = od0[b]
            iv = max([i for i in range(4) if av_v[b, i]], key=lambda i: q(i, id_))
        elif t_d[b]:
            iv = ov0[b]
            id_ = max([j for j in range(4) if av_d[b, j]], key=lambda j: q(iv, j))
        else:
            iv, id_ = ov0[b], od0[b]
        a1 = 4 * iv + id_
        y[b] = r[b] + GAMMA * (1 - term[b]) * min(qt[0, b, a1], qt[1, b, a1])
    return y


def test_combined_options_target_equals_algorithm_2_in_all_four_cases():
    B = 400
    q1, qt = RNG.normal(size=(B, 16)), RNG.normal(size=(2, B, 16))
    av_v, av_d = RNG.uniform(size=(B, 4)) < 0.5, RNG.uniform(size=(B, 4)) < 0.5
    av_v[:, 0] = av_d[:, 0] = True
    ov0, od0 = RNG.integers(0, 4, B), RNG.integers(0, 4, B)
    t_v, t_d = RNG.uniform(size=B) < 0.5, RNG.uniform(size=B) < 0.5
    assert {(a, b) for a, b in zip(t_v, t_d, strict=True)} == {(0, 0), (0, 1), (1, 0), (1, 1)}
    r, term = RNG.normal(size=B), RNG.uniform(size=B) < 0.1
    eye = np.eye(4, dtype=bool)
    mv = np.where(t_v[:, None], av_v, eye[ov0])
    md = np.where(t_d[:, None], av_d, eye[od0])
    next_mask = (mv[:, :, None] & md[:, None, :]).reshape(B, 16)
    y = clipped_double_option_target(*(jnp.asarray(x) for x in (q1, qt, next_mask, r, term)), GAMMA)
    ref = algorithm2_reference(q1, qt, av_v, av_d, t_v, t_d, ov0, od0, r, term)
    np.testing.assert_allclose(np.asarray(y), ref, rtol=1e-5, atol=1e-5)


def test_td3_target_smoothness_and_actor_objective_by_hand():
    qt = jnp.array([[1.0, 5.0], [2.0, 3.0]])  # twins x batch
    y = td3_target(qt, jnp.array([0.5, -1.0]), jnp.array([False, True]), 0.9)
    np.testing.assert_allclose(np.asarray(y), [0.5 + 0.9 * 1.0, -1.0])
    s = smoothness(jnp.array([[0.0, 1.0], [1.0, 1.0]]), jnp.array([[1.0, 1.0], [1.0, -1.0]]))
    assert float(s) == pytest.approx((1.0 + 4.0) / 2)
    q = jnp.array([[1.0, 2.0, 3.0, 4.0], [-1.0, 0.0, 5.0, 1.0]])
    avail = jnp.array([[True, False, True, False], [True, True, False, True]])
    assert float(hybrid_actor_objective(q, avail)) == pytest.approx(-((1 + 3) + (-1 + 0 + 1)) / 2)
