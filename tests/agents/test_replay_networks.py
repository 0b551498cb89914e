import jax
import jax.numpy as jnp
import numpy as np
import pytest

from optdrive.agents import replay
from optdrive.agents.networks import (
    Actor,
    Critic,
    HybridCritic,
    QNetwork,
    apply_twins,
    init_twins,
)

EX = {"obs": jnp.zeros(3), "a": jnp.zeros((), jnp.int32), "r": jnp.zeros(())}


def _batch(start, n):
    i = jnp.arange(start, start + n)
    return {"obs": jnp.stack([i, i, i], 1).astype(jnp.float32), "a": i, "r": i * 0.5}


def test_replay_ring_buffer_wraps_and_counts():
    buf = replay.init(EX, 5)
    buf = replay.add(buf, _batch(0, 3))
    assert int(buf.size) == 3 and int(buf.ptr) == 3
    buf = replay.add(buf, _batch(3, 4))  # 7 written into 5 slots: 5, 6 overwrite 0, 1
    assert int(buf.size) == 5 and int(buf.ptr) == 2
    np.testing.assert_array_equal(np.asarray(buf.data["a"]), [5, 6, 2, 3, 4])
    np.testing.assert_allclose(np.asarray(buf.data["r"]), [2.5, 3.0, 1.0, 1.5, 2.0])


def test_replay_samples_only_filled_slots_and_is_jittable():
    buf = replay.add(replay.init(EX, 100), _batch(10, 7))
    out = jax.jit(replay.sample, static_argnums=2)(buf, jax.random.PRNGKey(0), 500)
    a = np.asarray(out["a"])
    assert set(a.tolist()) == set(range(10, 17))  # every filled slot, nothing else
    np.testing.assert_allclose(np.asarray(out["obs"])[:, 0], a)  # fields stay aligned


def test_replay_bad_capacity():
    with pytest.raises(ValueError, match="capacity"):
        replay.init(EX, 0)


def test_network_shapes_and_twins_differ():
    obs = jnp.ones((7, 66))
    key = jax.random.PRNGKey(0)
    critic = Critic()
    tw = init_twins(critic, key, obs, jnp.zeros((7, 2)))
    q = apply_twins(critic, tw, obs, jnp.zeros((7, 2)))
    assert q.shape == (2, 7) and not np.allclose(q[0], q[1])
    qn = QNetwork(16)
    assert qn.apply(qn.init(key, obs), obs).shape == (7, 16)
    hc = HybridCritic(4)
    assert hc.apply(hc.init(key, obs, jnp.zeros((7, 1))), obs, jnp.zeros((7, 1))).shape == (7, 4)
    actor = Actor(2)
    mu = actor.apply(actor.init(key, obs), obs * 100)
    assert mu.shape == (7, 2) and np.all(np.abs(np.asarray(mu)) <= 1.0)
    sizes = [x.shape for x in jax.tree_util.tree_leaves(actor.init(key, obs))]
    assert (66, 32) in sizes and (32, 16) in sizes and (16, 8) in sizes and (8, 2) in sizes


def test_dense_dot_values_and_gradients_equal_the_plain_matmul():
    """The custom weight gradient (transposed input, plain matmul) is x^T g, and the
    input gradient g w^T, under vmap too (the seeds axis of training)."""
    import jax
    import jax.numpy as jnp

    from optdrive.agents.networks import dense_dot

    rng = np.random.default_rng(3)
    x = jnp.asarray(rng.normal(size=(5, 64, 67)), jnp.float32)
    w = jnp.asarray(rng.normal(size=(5, 67, 32)), jnp.float32)

    def loss(dot):  # as flax's Dense calls it
        return lambda x, w: jnp.sum(jnp.tanh(dot(x, w, (((x.ndim - 1,), (0,)), ((), ())))) ** 2)

    np.testing.assert_allclose(dense_dot(x[0], w[0], (((1,), (0,)), ((), ()))), x[0] @ w[0])
    ours = jax.vmap(jax.grad(loss(dense_dot), argnums=(0, 1)))(x, w)
    ref = jax.vmap(jax.grad(loss(jax.lax.dot_general), argnums=(0, 1)))(x, w)
    for a, b in zip(ours, ref, strict=True):
        np.testing.assert_allclose(a, b, rtol=2e-5, atol=2e-5)
    # one observation (acting): a 1-D input
    g1 = jax.grad(loss(dense_dot), argnums=1)(x[0, 0], w[0])
    g1_ref = jax.grad(loss(jax.lax.dot_general), argnums=1)(x[0, 0], w[0])
    np.testing.assert_allclose(g1, g1_ref, rtol=2e-5, atol=2e-5)
    with pytest.raises(ValueError, match="dimension_numbers"):
        dense_dot(x[0], w[0], (((0,), (0,)), ((), ())))


def test_critic_first_layer_takes_its_inputs_as_parts_like_dense_on_the_concatenation():
    """PartsDense has nn.Dense's parameters (names, initial values) and outputs; the input
    gradients of each part (the action's drives the actor) equal those of the
    concatenation, under vmap (the seeds axis)."""
    import flax.linen as nn

    from optdrive.agents.networks import PartsDense, parts_matmul

    class Ref(nn.Module):
        hidden: tuple = (64, 32)

        @nn.compact
        def __call__(self, obs, a):
            x = jnp.concatenate([obs, a], axis=-1)
            for h in self.hidden:
                x = nn.relu(nn.Dense(h)(x))
            return nn.Dense(4)(x)

    class RefCritic(nn.Module):  # the module path of HybridCritic's MLP
        @nn.compact
        def __call__(self, obs, a):
            return Ref(name="MLP_0")(obs, a)

    rng = np.random.default_rng(5)
    obs = jnp.asarray(rng.normal(size=(3, 16, 66)), jnp.float32)
    a = jnp.asarray(rng.uniform(-1, 1, size=(3, 16, 1)), jnp.float32)
    key = jax.random.PRNGKey(7)
    ours, ref = HybridCritic(4), RefCritic()
    p, p_ref = ours.init(key, obs[0], a[0]), ref.init(key, obs[0], a[0])
    assert jax.tree_util.tree_structure(p) == jax.tree_util.tree_structure(p_ref)
    for x, y in zip(jax.tree_util.tree_leaves(p), jax.tree_util.tree_leaves(p_ref), strict=True):
        np.testing.assert_array_equal(x, y)
    np.testing.assert_allclose(ours.apply(p, obs, a), ref.apply(p, obs, a), rtol=1e-5, atol=1e-5)

    def grads(m):
        f = lambda o, a: jnp.sum(jnp.tanh(m.apply(p, o, a)) ** 2)  # noqa: E731
        return jax.vmap(jax.grad(f, argnums=(0, 1)))(obs, a)

    for x, y in zip(grads(ours), grads(ref), strict=True):
        np.testing.assert_allclose(x, y, rtol=1e-4, atol=1e-5)
    w = jnp.asarray(rng.normal(size=(67, 8)), jnp.float32)
    np.testing.assert_allclose(
        parts_matmul((obs, a), w), jnp.concatenate([obs, a], -1) @ w, rtol=1e-5
    )
    assert PartsDense(8).init(key, (obs, a))["params"]["kernel"].shape == (67, 8)
