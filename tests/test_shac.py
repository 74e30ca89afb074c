"""SHAC's pieces against their definitions: the TD(λ) targets against the
forward view (a λ-weighted mix of n-step returns, written out), the running
observation statistics against NumPy's mean and variance of all batches."""

import jax.numpy as jnp
import numpy as np

from qpjax.envs import shac


def _forward_view(r, v, ended, gamma, lam):
    """``G_t^λ = (1 − λ) Σ_{n=1}^{H−t−1} λ^{n−1} G_t^(n) + λ^{H−t−1} G_t^(H−t)`` with
    ``G_t^(n) = Σ_{k<n} γᵏ r_{t+k} + γⁿ V(o_{t+n})``, cut at an episode's end (no
    reward nor value after it)."""
    H = len(r)
    out = np.zeros(H)
    for t in range(H):

        def n_step(n):
            g = 0.0
            for k in range(n):
                g += gamma**k * r[t + k]
                if ended[t + k]:
                    return g
            return g + gamma**n * v[t + n]

        out[t] = (1 - lam) * sum(lam ** (n - 1) * n_step(n) for n in range(1, H - t)) + lam ** (H - t - 1) * n_step(
            H - t
        )
    return out


def test_lambda_returns_match_the_forward_view():
    rng = np.random.default_rng(0)
    H, N = 7, 3
    r, v = rng.normal(size=(H, N)), rng.normal(size=(H + 1, N))
    ended = np.zeros((H, N), bool)
    ended[3, 1] = True  # an episode that ends inside the window
    ended[6, 2] = True  # ... at its last step
    g = np.asarray(shac.lambda_returns(jnp.asarray(r), jnp.asarray(v), jnp.asarray(ended), 0.97, 0.9))
    for i in range(N):
        alive = np.cumprod(np.concatenate([[True], ~ended[:-1, i]])).astype(bool)  # steps before the end
        ref = _forward_view(r[:, i], v[:, i], ended[:, i], 0.97, 0.9)
        np.testing.assert_allclose(g[alive, i], ref[alive], rtol=1e-12)


def test_normalizer_keeps_the_mean_and_variance_of_every_batch():
    rng = np.random.default_rng(1)
    batches = [rng.normal(loc=3.0, scale=s, size=(n, 4)) for s, n in ((1.0, 5), (0.1, 17), (10.0, 2))]
    stats = shac.init_normalizer(4, jnp.float64)
    for b in batches:
        stats = shac.update_normalizer(stats, jnp.asarray(b))
    every = np.concatenate(batches)
    np.testing.assert_allclose(np.asarray(stats["mean"]), every.mean(0), rtol=1e-12)
    np.testing.assert_allclose(np.asarray(stats["m2"]) / len(every), every.var(0), rtol=1e-12)
    x = jnp.asarray(every[:3])
    ref = np.clip((every[:3] - every.mean(0)) / every.std(0), -10, 10)
    np.testing.assert_allclose(np.asarray(shac.normalize(stats, x)), ref, rtol=1e-10)


def test_linear_decay_takes_each_rate_to_zero_over_the_iterations():
    """Adam's step on a constant gradient is the learning rate (bias-corrected
    moments give ``m̂ / √v̂ = sign g``): with ``"linear"`` the actor's ``k``-th
    step is ``lr (1 − k / iterations)`` and the critic's falls over
    ``iterations × critic_steps`` steps; with ``"constant"`` it stays ``lr``; an
    unknown decay is refused by name."""
    import optax
    import pytest

    from qpjax.errors import ConfigurationError

    iterations, critic_steps, lr = 10, 3, 0.01
    for decay in ("linear", "constant"):
        actor, critic = shac.optimizers(
            lr, 2 * lr, iterations, critic_steps, max_grad_norm=1.0, learning_rate_decay=decay
        )
        for opt, rate, n in ((actor, lr, iterations), (critic, 2 * lr, iterations * critic_steps)):
            x = jnp.zeros(2)
            state = opt.init(x)
            for k in range(n):
                updates, state = opt.update(jnp.array([0.3, -0.4]), state, x)  # norm 0.5: not clipped
                expected = rate * (1.0 - k / n) if decay == "linear" else rate
                np.testing.assert_allclose(np.asarray(updates), [-expected, expected], rtol=1e-4, atol=1e-9)
                x = optax.apply_updates(x, updates)
    with pytest.raises(ConfigurationError, match="learning_rate_decay must be 'constant' or 'linear'"):
        shac.optimizers(lr, lr, iterations, critic_steps, 1.0, "cosine")


def test_minibatches_that_do_not_split_the_window_are_refused_before_building():
    """``horizon * num_envs`` samples split into ``critic_minibatches``: 5 × 2 = 10
    into 4 is refused by name, before any env or compile (the error used to be
    a reshape ``TypeError`` deep in the first iteration's trace)."""
    import pytest

    from qpjax.errors import ConfigurationError

    with pytest.raises(ConfigurationError, match="critic_minibatches=4 does not divide it"):
        shac.train("NoSuchEnv", num_envs=2, horizon=5, critic_minibatches=4)
