"""The learners (TD3, options DQN, P-DQN) against plain NumPy references of their targets,
losses, greedy policies and update strides.

Network forwards go through the flax modules (`module.apply`); everything else (the choice
of o', the twin minimum, the discounting, the losses) is recomputed here in float64 NumPy.
Online and target networks are given different parameters so that mixing them up shows.
"""

import functools

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from optdrive.agents.base import (
    epsilon_greedy,
    first_twin,
    smoothed_target_action,
    truncated_gaussian,
)
from optdrive.agents.config import AgentConfig
from optdrive.agents.registry import make_learner

OBS = 5
B = 8
GAMMA = 0.9
TOL = {"rtol": 1e-5, "atol": 1e-6}


# -- helpers -------------------------------------------------------------------------------
def f64(x):
    return np.asarray(x, dtype=np.float64)


def twin(params, i):
    return params[i]


def leaves(tree):
    return [np.asarray(x) for x in jax.tree_util.tree_leaves(tree)]


def tree_equal(a, b):
    la, lb = leaves(a), leaves(b)
    return len(la) == len(lb) and all(np.array_equal(x, y) for x, y in zip(la, lb, strict=True))


def assert_tree_close(a, b):
    for x, y in zip(leaves(a), leaves(b), strict=True):
        np.testing.assert_allclose(x, y, rtol=1e-5, atol=1e-6)


def state(learner, seed=0):
    """Initial state whose target networks differ from the online ones."""
    ls = learner.init(jax.random.PRNGKey(seed))
    other = learner.init(jax.random.PRNGKey(seed + 100))
    return ls.replace(critic_target=other.critic, actor_target=other.actor)


def batch(learner, rng, b=B):
    """A random batch (NumPy, replay-buffer dtypes); masks all open unless overwritten."""
    n, c = learner.n_choices, learner.cont_dim
    return {
        "obs": rng.normal(size=(b, OBS)).astype(np.float32),
        "a_cont": rng.uniform(-1, 1, (b, c)).astype(np.float32),
        "a_disc": rng.integers(0, n, b).astype(np.int32),
        "reward": rng.normal(size=b).astype(np.float32),
        "next_obs": rng.normal(size=(b, OBS)).astype(np.float32),
        "terminated": np.zeros(b, bool),
        "next_mask": np.ones((b, n), bool),
        "avail": np.ones((b, n), bool),
    }


def jb(b):
    return {k: jnp.asarray(v) for k, v in b.items()}


def batch_np(b):
    return {k: np.asarray(v) for k, v in b.items()}


def random_masks(rng, shape, p=0.5):
    """Random bool masks (..., n) with at least one open entry per row."""
    m = rng.uniform(size=shape) < p
    rows = np.argwhere(~m.any(-1))
    for r in rows:
        m[tuple(r) + (rng.integers(shape[-1]),)] = True
    return m


def masked_argmax_np(q, mask):
    """Row-wise argmax of q (B, n) over the True entries of mask (written as a loop)."""
    out = np.empty(len(q), int)
    for i in range(len(q)):
        cand = np.flatnonzero(mask[i])
        out[i] = cand[np.argmax(q[i, cand])]
    return out


def discounted(r, term, q_min, gamma=GAMMA):
    return f64(r) + gamma * (1.0 - f64(term)) * q_min


# -- NumPy references of each learner's pieces (network forwards via module.apply) --------
def q_sa(learner, params, obs, a_cont, a_disc):
    """q(s, a) of one twin parameter set, as (B,) float64, for the learner's action kind."""
    if learner.mode.name == "continuous":
        return f64(learner.critic.apply(params, obs, a_cont))
    if learner.mode.name == "hybrid":
        q = f64(learner.critic.apply(params, obs, a_cont))
    else:
        q = f64(learner.qnet.apply(params, obs))
    return q[np.arange(len(q)), a_disc]


def q_all(learner, params, obs, a_cont=None):
    """q(s, .) (B, n) of one twin (options / combined), or q(s, (a_cont, .)) (hybrid)."""
    if learner.mode.name == "hybrid":
        return f64(learner.critic.apply(params, obs, a_cont))
    return f64(learner.qnet.apply(params, obs))


def reference_target(learner, ls, b, gamma=GAMMA):
    """y of the learner's setup with no target smoothing noise, from the generic formulas."""
    s1 = b["next_obs"]
    if learner.mode.name == "continuous":
        a1 = learner.actor.apply(ls.actor_target, s1)
        qt = [f64(learner.critic.apply(twin(ls.critic_target, i), s1, a1)) for i in range(2)]
        return discounted(b["reward"], b["terminated"], np.minimum(*qt), gamma)
    v1 = learner.actor.apply(ls.actor_target, s1) if learner.mode.name == "hybrid" else None
    q1 = q_all(learner, first_twin(ls.critic), s1, v1)
    o1 = masked_argmax_np(q1, b["next_mask"])
    qt = [q_all(learner, twin(ls.critic_target, i), s1, v1)[np.arange(len(o1)), o1] for i in (0, 1)]
    return discounted(b["reward"], b["terminated"], np.minimum(*qt), gamma)


# -- 1. options DQN: Algorithm 1 ------------------------------------------------------------
def test_options_dqn_target_follows_algorithm_1():
    learner = make_learner("options", AgentConfig(gamma=GAMMA), OBS)
    ls = state(learner, 0)
    rng = np.random.default_rng(1)
    b = batch(learner, rng)
    q1 = f64(learner.qnet.apply(first_twin(ls.critic), b["next_obs"]))
    qt = np.stack(
        [f64(learner.qnet.apply(twin(ls.critic_target, i), b["next_obs"])) for i in (0, 1)]
    )

    # rows 0-3: s' is not in the termination set of the active option, which continues;
    # the active option is the worst by q1' so that an unpruned argmax would differ
    continues = np.arange(B) < 4
    active = np.argmin(q1, axis=1)
    # rows 4-7: the option terminates: o' = argmax over O_av(s'); rows 4, 5 close the best
    best = np.argmax(q1, axis=1)
    avail_next = random_masks(rng, (B, 6), 0.6)
    avail_next[4:6] = True
    avail_next[[4, 5], best[4:6]] = False
    eye = np.eye(6, dtype=bool)
    b["next_mask"] = np.where(continues[:, None], eye[active], avail_next)
    b["terminated"][[3, 7]] = True  # one terminal transition in each case

    y_ref = np.empty(B)
    for i in range(B):
        if continues[i]:
            o1 = active[i]
        else:
            cand = [o for o in range(6) if avail_next[i, o]]
            o1 = max(cand, key=lambda o, i=i: q1[i, o])
        y_ref[i] = b["reward"][i] + GAMMA * (1 - b["terminated"][i]) * min(
            qt[0, i, o1], qt[1, i, o1]
        )

    y = learner.critic_target(ls, jb(b))
    assert y.shape == (B,)
    np.testing.assert_allclose(f64(y), y_ref, **TOL)
    np.testing.assert_allclose(f64(y)[[3, 7]], b["reward"][[3, 7]], **TOL)
    # the test can tell: taking the unpruned argmax of q1' would give another target
    unpruned = np.minimum(qt[0], qt[1])[np.arange(B), best]
    assert not np.allclose(y_ref[:3], discounted(b["reward"], b["terminated"], unpruned)[:3])


# -- 2. combined options: Algorithm 2's four cases -------------------------------------------
def test_combined_target_follows_algorithm_2_four_cases():
    learner = make_learner("combined", AgentConfig(gamma=GAMMA), OBS)
    ls = state(learner, 1)
    rng = np.random.default_rng(2)
    nb = 16
    b = batch(learner, rng, nb)
    q1 = f64(learner.qnet.apply(first_twin(ls.critic), b["next_obs"])).reshape(nb, 4, 4)
    qt = np.stack(
        [f64(learner.qnet.apply(twin(ls.critic_target, i), b["next_obs"])) for i in (0, 1)]
    )

    # rows 4k..4k+3 are case k: 0 both terminate, 1 only v, 2 only d, 3 neither
    case = np.arange(nb) // 4
    t_v, t_d = np.isin(case, (0, 1)), np.isin(case, (0, 2))
    ov0, od0 = rng.integers(0, 4, nb), rng.integers(0, 4, nb)
    av_v, av_d = random_masks(rng, (nb, 4)), random_masks(rng, (nb, 4))
    av_v[[0, 4]] = av_d[[0, 8]] = True  # some wide-open rows too
    eye = np.eye(4, dtype=bool)
    mv = np.where(t_v[:, None], av_v, eye[ov0])
    md = np.where(t_d[:, None], av_d, eye[od0])
    b["next_mask"] = (mv[:, :, None] & md[:, None, :]).reshape(nb, 16)
    b["terminated"][[1, 6, 11, 15]] = True

    y_ref = np.empty(nb)
    for i in range(nb):
        q = q1[i]  # q1'(s', (o_v, o_d)) as a 4 x 4 table
        if case[i] == 0:  # both terminate: best pair of O_av_v(s') x O_av_d(s')
            pairs = [(v, d) for v in range(4) for d in range(4) if av_v[i, v] and av_d[i, d]]
            v1, d1 = max(pairs, key=lambda p, q=q: q[p])
        elif case[i] == 1:  # only the longitudinal option terminates
            d1 = od0[i]
            v1 = max(np.flatnonzero(av_v[i]), key=lambda v, q=q, d1=d1: q[v, d1])
        elif case[i] == 2:  # only the lateral option terminates
            v1 = ov0[i]
            d1 = max(np.flatnonzero(av_d[i]), key=lambda d, q=q, v1=v1: q[v1, d])
        else:  # neither: both continue
            v1, d1 = ov0[i], od0[i]
        a1 = 4 * v1 + d1
        y_ref[i] = b["reward"][i] + GAMMA * (1 - b["terminated"][i]) * min(qt[:, i, a1])

    y = learner.critic_target(ls, jb(b))
    np.testing.assert_allclose(f64(y), y_ref, **TOL)


# -- 3. critic loss reported by update ----------------------------------------------------------
@pytest.mark.parametrize("setup", ["options", "continuous", "hybrid"])
def test_update_reports_twin_mse_of_pre_update_params(setup):
    cfg = AgentConfig(gamma=GAMMA, lr_critic=1e-2, target_noise=0.0)
    learner = make_learner(setup, cfg, OBS)
    ls = state(learner, 2)
    rng = np.random.default_rng(3)
    b = batch(learner, rng)
    b["next_mask"] = random_masks(rng, (B, learner.n_choices))
    b["terminated"][2] = True

    y = reference_target(learner, ls, b)
    q = np.stack(
        [q_sa(learner, twin(ls.critic, i), b["obs"], b["a_cont"], b["a_disc"]) for i in (0, 1)]
    )
    loss_ref = sum(np.mean((q[i] - y) ** 2) for i in (0, 1))

    new, metrics = jax.jit(learner.update)(ls, jb(b), jax.random.PRNGKey(0), 1)
    np.testing.assert_allclose(float(metrics["critic_loss"]), loss_ref, rtol=1e-5)
    np.testing.assert_allclose(float(metrics["q_mean"]), q.mean(), rtol=1e-5, atol=1e-6)
    assert not tree_equal(new.critic, ls.critic)  # a gradient step was taken


# -- 4. TD3 target and target policy smoothing --------------------------------------------------
def test_td3_target_without_noise_is_clipped_double_q_at_target_actor():
    learner = make_learner("continuous", AgentConfig(gamma=GAMMA, target_noise=0.0), OBS)
    ls = state(learner, 3)
    rng = np.random.default_rng(4)
    b = batch(learner, rng)
    b["terminated"][[0, 5]] = True

    a1 = learner.actor.apply(ls.actor_target, b["next_obs"])
    qt = [f64(learner.critic.apply(twin(ls.critic_target, i), b["next_obs"], a1)) for i in (0, 1)]
    y_ref = f64(b["reward"]) + GAMMA * (1 - b["terminated"]) * np.minimum(qt[0], qt[1])
    y = learner.critic_target(ls, jb(b), learner.update_noise(jax.random.PRNGKey(7), (), B))
    np.testing.assert_allclose(f64(y), y_ref, **TOL)
    np.testing.assert_allclose(f64(y)[[0, 5]], b["reward"][[0, 5]], **TOL)


def test_td3_target_smoothing_noise_is_clipped_and_bounded():
    cfg = AgentConfig(target_noise=1.0, target_noise_clip=0.3)
    rng = np.random.default_rng(5)
    mu = jnp.asarray(rng.uniform(-1, 1, (2000, 2)).astype(np.float32))
    a = np.asarray(
        smoothed_target_action(jax.random.normal(jax.random.PRNGKey(0), mu.shape), mu, cfg)
    )
    dev = np.abs(a - np.asarray(mu))
    assert np.all(a >= -1.0) and np.all(a <= 1.0)
    assert np.all(dev <= cfg.target_noise_clip + 1e-6)
    inner = np.all(np.abs(np.asarray(mu)) < 1 - cfg.target_noise_clip, axis=-1)
    assert np.mean(dev[inner] > 1e-3) > 0.9  # noise is there
    assert np.mean(np.isclose(dev[inner], cfg.target_noise_clip, atol=1e-6)) > 0.5  # clipped
    assert np.any(np.abs(a) == 1.0)  # and the action is clipped to the box

    learner = make_learner("continuous", cfg.replace(gamma=GAMMA), OBS)
    ls = state(learner, 4)
    b = jb(batch(learner, rng))
    n1, n2 = (learner.update_noise(jax.random.PRNGKey(k), (), B) for k in (1, 2))
    y1, y2 = learner.critic_target(ls, b, n1), learner.critic_target(ls, b, n1)
    np.testing.assert_array_equal(np.asarray(y1), np.asarray(y2))  # a function of the draws
    assert not np.allclose(np.asarray(y1), np.asarray(learner.critic_target(ls, b, n2)))
    assert not np.allclose(np.asarray(y1), reference_target(learner, ls, batch_np(b)))


# -- 5. TD3 actor loss ----------------------------------------------------------------------
def test_td3_actor_loss_by_numpy():
    lam = 0.7
    learner = make_learner("continuous", AgentConfig(smooth_lambda=lam), OBS)
    ls = state(learner, 5)
    b = batch(learner, np.random.default_rng(6))
    actor = ls.actor_target  # any actor parameters; not the state's online actor
    mu = learner.actor.apply(actor, b["obs"])
    mu1 = f64(learner.actor.apply(actor, b["next_obs"]))
    q1 = f64(learner.critic.apply(first_twin(ls.critic), b["obs"], mu))
    ref = -np.mean(q1) + lam * np.mean(np.sum((mu1 - f64(b["a_cont"])) ** 2, axis=-1))
    loss = learner.actor_loss(actor, ls.critic, jb(b))
    np.testing.assert_allclose(float(loss), ref, rtol=1e-5, atol=1e-6)
    q2 = f64(learner.critic.apply(twin(ls.critic, 1), b["obs"], mu))
    assert not np.isclose(np.mean(q1), np.mean(q2))  # the test tells the twins apart


# -- 6. P-DQN target and actor loss ---------------------------------------------------------
def test_pdqn_target_without_noise_by_numpy():
    learner = make_learner("hybrid", AgentConfig(gamma=GAMMA, target_noise=0.0), OBS)
    ls = state(learner, 6)
    rng = np.random.default_rng(7)
    b = batch(learner, rng)
    b["next_mask"] = random_masks(rng, (B, 4))
    b["next_mask"][0] = [False, False, True, False]  # one open option only
    b["terminated"][4] = True

    v1 = learner.actor.apply(ls.actor_target, b["next_obs"])  # mu'(s'), the target actor
    q1 = f64(learner.critic.apply(first_twin(ls.critic), b["next_obs"], v1))
    o1 = np.array(
        [
            max(np.flatnonzero(m), key=lambda o, q=q: q[o])
            for q, m in zip(q1, b["next_mask"], strict=True)
        ]
    )
    qt = [f64(learner.critic.apply(twin(ls.critic_target, i), b["next_obs"], v1)) for i in (0, 1)]
    qmin = np.minimum(qt[0][np.arange(B), o1], qt[1][np.arange(B), o1])
    y_ref = f64(b["reward"]) + GAMMA * (1 - b["terminated"]) * qmin
    assert o1[0] == 2
    y = learner.critic_target(ls, jb(b), learner.update_noise(jax.random.PRNGKey(0), (), B))
    np.testing.assert_allclose(f64(y), y_ref, **TOL)


def test_pdqn_actor_loss_sums_available_options_only():
    lam = 0.3
    learner = make_learner("hybrid", AgentConfig(smooth_lambda=lam), OBS)
    ls = state(learner, 7)
    rng = np.random.default_rng(8)
    b = batch(learner, rng)
    b["avail"] = random_masks(rng, (B, 4))
    b["avail"][3] = False  # nothing available: no term from this row
    actor = ls.actor
    mu = learner.actor.apply(actor, b["obs"])
    mu1 = f64(learner.actor.apply(actor, b["next_obs"]))
    q = f64(learner.critic.apply(first_twin(ls.critic), b["obs"], mu))  # (B, 4)

    rows = [sum(q[i, o] for o in range(4) if b["avail"][i, o]) for i in range(B)]
    assert rows[3] == 0
    first = -sum(rows[i] for i in range(B) if i != 3) / B  # the empty row still counts in B
    smooth = np.mean(np.sum((mu1 - f64(b["a_cont"])) ** 2, axis=-1))
    loss = learner.actor_loss(actor, ls.critic, jb(b))
    np.testing.assert_allclose(float(loss), first + lam * smooth, rtol=1e-5, atol=1e-6)
    no_smooth = make_learner("hybrid", AgentConfig(smooth_lambda=0.0), OBS)
    np.testing.assert_allclose(
        float(no_smooth.actor_loss(actor, ls.critic, jb(b))), first, rtol=1e-5, atol=1e-6
    )


# -- 7. greedy and epsilon-greedy choices stay in the mask ----------------------------------
@functools.cache
def greedy_setup(setup):
    learner = make_learner(setup, AgentConfig(), OBS)
    ls = learner.init(jax.random.PRNGKey(11))
    return learner, ls, jax.jit(learner.greedy)


@pytest.mark.parametrize("setup,n", [("options", 6), ("combined", 16), ("hybrid", 4)])
@settings(max_examples=50, deadline=None)
@given(data=st.data())
def test_greedy_picks_the_best_open_choice(setup, n, data):
    mask = np.array(data.draw(st.lists(st.booleans(), min_size=n, max_size=n).filter(any)))
    seed = data.draw(st.integers(0, 2**32 - 1))
    obs = (3 * np.random.default_rng(seed).normal(size=OBS)).astype(np.float32)
    learner, ls, greedy = greedy_setup(setup)
    a_cont, a_disc = greedy(ls, jnp.asarray(obs), jnp.asarray(mask))
    a_disc = int(a_disc)
    assert mask[a_disc]
    assert a_cont.shape == (learner.cont_dim,)
    if setup == "hybrid":
        mu = learner.actor.apply(ls.actor, obs)
        np.testing.assert_allclose(np.asarray(a_cont), np.asarray(mu), rtol=1e-6)
        q = f64(learner.critic.apply(first_twin(ls.critic), obs, mu))
    else:
        q = f64(learner.qnet.apply(first_twin(ls.critic), obs))
    assert q[a_disc] >= q[mask].max() - 1e-6


@pytest.mark.parametrize("n", [4, 6, 16])
def test_epsilon_greedy_explores_only_open_choices(n):
    rng = np.random.default_rng(n)
    q = jnp.asarray(rng.normal(size=n).astype(np.float32))
    mask = np.zeros(n, bool)
    mask[rng.choice(n, size=3, replace=False)] = True
    mask[np.argmax(np.asarray(q))] = False  # the best choice is closed
    k_pick, k_coin = jax.random.split(jax.random.PRNGKey(n))
    u_pick = jax.random.uniform(k_pick, (6000, n))
    u_coin = jax.random.uniform(k_coin, (6000,))
    pick = jax.jit(jax.vmap(epsilon_greedy, in_axes=(0, 0, None, None, None)))
    explore = np.asarray(pick(u_pick, u_coin, q, jnp.asarray(mask), 1.0))
    assert mask[explore].all()
    counts = np.bincount(explore, minlength=n)[mask]
    expected = len(u_coin) / mask.sum()
    assert np.all(np.abs(counts - expected) < 0.15 * expected)  # uniform over the open ones
    exploit = np.asarray(pick(u_pick, u_coin, q, jnp.asarray(mask), 0.0))
    assert np.all(exploit == masked_argmax_np(np.asarray(q)[None], mask[None])[0])
    half = np.asarray(pick(u_pick, u_coin, q, jnp.asarray(mask), 0.5))
    np.testing.assert_array_equal(half, np.where(np.asarray(u_coin) < 0.5, explore, exploit))

    # batched masks, one row per draw
    qb = jnp.asarray(rng.normal(size=(500, n)).astype(np.float32))
    mb = random_masks(rng, (500, n), 0.3)
    out = np.asarray(epsilon_greedy(u_pick[:500], u_coin[:500], qb, jnp.asarray(mb), 1.0))
    assert mb[np.arange(500), out].all()


@pytest.mark.parametrize("mu, sigma", [(0.0, 0.5), (0.9, 0.3), (-0.95, 0.05)])
def test_truncated_gaussian_from_uniforms_matches_the_truncated_normal(mu, sigma):
    """Inverting the CDF at uniform draws gives N(mu, sigma^2) truncated to [-1, 1]: its
    quantiles equal scipy-free reference quantiles of jax's own sampler, and sigma = 0
    returns mu exactly."""
    u = jax.random.uniform(jax.random.PRNGKey(3), (200_000,), minval=1e-7, maxval=1.0)
    x = np.asarray(truncated_gaussian(u, jnp.full(u.shape, mu), sigma))
    assert x.min() >= -1.0 and x.max() <= 1.0
    ref = mu + sigma * np.asarray(
        jax.random.truncated_normal(
            jax.random.PRNGKey(4), (-1 - mu) / sigma, (1 - mu) / sigma, (200_000,)
        )
    )
    q = [0.05, 0.25, 0.5, 0.75, 0.95]
    np.testing.assert_allclose(np.quantile(x, q), np.quantile(ref, q), atol=0.02 * sigma + 1e-3)
    assert np.all(np.asarray(truncated_gaussian(u[:5], jnp.full(5, mu), 0.0)) == np.float32(mu))


def test_behaviour_draws_of_an_episode_give_the_same_actions_as_per_step_keys():
    """act(key) is act_from_noise(act_noise(key)): the training loop's draws made up front
    change nothing but when they are drawn."""
    for setup in ("continuous", "options", "combined", "hybrid"):
        learner = make_learner(setup, AgentConfig(), OBS)
        ls = learner.init(jax.random.PRNGKey(0))
        obs = jnp.asarray(np.random.default_rng(1).normal(size=OBS), jnp.float32)
        mask = jnp.ones(learner.n_choices, bool)
        keys = jax.random.split(jax.random.PRNGKey(2), 3)
        u = jax.vmap(learner.act_noise)(keys)
        for k, uk in zip(keys, u, strict=True):
            a = learner.act(ls, obs, mask, k, 0.5, 0.3)
            b = learner.act_from_noise(ls, obs, mask, uk, 0.5, 0.3)
            for x, y in zip(a, b, strict=True):
                np.testing.assert_array_equal(x, y)
        r = learner.random_from_noise(u[0], mask.at[0].set(learner.n_choices == 1))
        assert np.all(np.abs(np.asarray(r[0])) <= 1.0) and r[0].shape == (learner.cont_dim,)
        assert learner.n_choices == 1 or r[1] != 0  # a closed choice is never drawn


# -- 8. delayed actor updates and target averaging --------------------------------------------
@pytest.mark.parametrize("setup", ["continuous", "hybrid", "options"])
def test_strides_delay_actor_and_target_updates(setup):
    tau = 0.3
    cfg = AgentConfig(actor_stride=2, target_stride=2, tau=tau, lr_critic=1e-2, lr_actor=1e-2)
    learner = make_learner(setup, cfg, OBS)
    ls = state(learner, 8)
    rng = np.random.default_rng(9)
    b = batch(learner, rng)
    b["next_mask"] = random_masks(rng, (B, learner.n_choices))
    b["avail"] = random_masks(rng, (B, learner.n_choices))
    update = jax.jit(learner.update)
    has_actor = setup != "options"

    off, m_off = update(ls, jb(b), jax.random.PRNGKey(0), 1)
    assert not tree_equal(off.critic, ls.critic)  # critics learn every step
    assert tree_equal(off.critic_target, ls.critic_target)
    assert tree_equal(off.actor, ls.actor) and tree_equal(off.actor_target, ls.actor_target)
    assert tree_equal(off.actor_opt, ls.actor_opt)
    assert np.isnan(float(m_off["actor_loss"]))

    on, m_on = update(ls, jb(b), jax.random.PRNGKey(0), 0)
    # step 0 updates the critic exactly as step 1 does (same batch, key and optimiser state)
    assert_tree_close(on.critic, off.critic)
    assert not tree_equal(on.critic_target, ls.critic_target)
    expected = jax.tree_util.tree_map(
        lambda new, old: tau * new + (1 - tau) * old, on.critic, ls.critic_target
    )
    assert_tree_close(on.critic_target, expected)
    if has_actor:
        assert np.isfinite(float(m_on["actor_loss"]))
        assert not tree_equal(on.actor, ls.actor)
        expected = jax.tree_util.tree_map(
            lambda new, old: tau * new + (1 - tau) * old, on.actor, ls.actor_target
        )
        assert_tree_close(on.actor_target, expected)
    else:
        assert np.isnan(float(m_on["actor_loss"]))
