"""Short-horizon actor–critic (SHAC) through the physics and the QP action layer.

The actor is :mod:`qpjax.envs.apg`'s policy ``π_θ(o) = tanh(MLP_θ(o))``, the
critic an MLP ``V_φ(o)``; both see observations normalized by running
statistics. One iteration rolls ``num_envs`` envs ``horizon`` control steps
from where the last left them (an env whose episode ended starts a new one)
and takes one actor step on the gradient of the window's return closed by the
target critic::

    L(θ) = −(1 / (N H)) Σ_envs [ Σ_{t < H} γᵗ m_t r_t + γᴴ m_H V_φ̄(o_H) ],

``m_t`` = 1 until the env's episode ends (an episode's end is terminal: its
observation carries the time left, and after it nothing is earned).
``∇_θ L`` is exact reverse mode through every MJX step and every QP of the
hierarchy; the window's start state is a constant. The critic then regresses,
for ``critic_iterations`` Adam steps on minibatches of the window, onto the
TD(λ) returns of the window under the target critic ``φ̄``::

    G_t = r_t + γ [(1 − λ) V_φ̄(o_{t+1}) + λ G_{t+1}],   G_H = V_φ̄(o_H),

(``G_t = r_t`` where the episode ended at ``t``), and ``φ̄ ← α φ̄ + (1 − α) φ``.
This is SHAC (Xu et al., "Accelerated policy learning with parallel
differentiable simulation", ICLR 2022) on qpjax envs: the learned value lets a
short window see past its end, which plain APG (:mod:`qpjax.envs.apg`) cannot.

Evaluation (the policy's action, ``num_eval_envs`` fresh episodes) and the
record are :mod:`qpjax.envs.apg`'s, so the two trainers and PPO are compared
on one scale; the training episodes' hard-limit violations are counted as
PPO's are.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import optax

from qpjax import envs
from qpjax.envs.apg import episode_ended, evaluator, init_policy, mlp, policy, restarter, run_training
from qpjax.envs.common import violation_metrics
from qpjax.errors import ConfigurationError


def init_normalizer(size: int, dtype=jnp.float32) -> dict:
    """Running observation statistics: count, mean and sum of squared deviations."""
    return {"count": jnp.zeros((), dtype), "mean": jnp.zeros(size, dtype), "m2": jnp.zeros(size, dtype)}


def update_normalizer(stats: dict, obs: jax.Array) -> dict:
    """The statistics with the batch ``obs (…, size)`` added (Chan's parallel update)."""
    x = obs.reshape(-1, obs.shape[-1])
    n = jnp.asarray(x.shape[0], stats["count"].dtype)
    mean_b = jnp.mean(x, axis=0)
    m2_b = jnp.sum((x - mean_b) ** 2, axis=0)
    total = stats["count"] + n
    delta = mean_b - stats["mean"]
    return {
        "count": total,
        "mean": stats["mean"] + delta * n / total,
        "m2": stats["m2"] + m2_b + delta**2 * stats["count"] * n / total,
    }


def normalize(stats: dict, obs: jax.Array) -> jax.Array:
    """``(o − mean) / std``, clipped to ±10 (std floored at 1e-3)."""
    std = jnp.sqrt(stats["m2"] / jnp.maximum(stats["count"], 1.0))
    return jnp.clip((obs - stats["mean"]) / jnp.maximum(std, 1e-3), -10.0, 10.0)


def value(params: list, obs: jax.Array) -> jax.Array:
    """The critic ``V(obs)``: :func:`~qpjax.envs.apg.mlp` with one output, ``(…, o) -> (…)``."""
    return mlp(params, obs)[..., 0]


def lambda_returns(rewards, values, ended, gamma: float, lam: float):
    """TD(λ) targets ``(H, N)`` of a window: ``rewards (H, N)``, ``values (H + 1, N)``
    (``V(o_0) … V(o_H)``, target critic), ``ended (H, N)`` (the episode ended at
    that step)."""

    def back(g_next, x):
        r, v_next, end = x
        g = r + gamma * ((1.0 - lam) * v_next + lam * g_next) * (1.0 - end)
        return g, g

    _, g = jax.lax.scan(back, values[-1], (rewards, values[1:], ended.astype(rewards.dtype)), reverse=True)
    return g


def make_functions(
    env,
    horizon: int,
    num_envs: int,
    num_eval_envs: int,
    gamma: float,
    lam: float,
    actor_optimizer,
    critic_optimizer,
    critic_iterations: int,
    critic_minibatches: int,
    target_alpha: float,
    action_noise: float = 0.0,
):
    """``(reset, iteration, evaluate)``, jitted (``evaluate((actor, stats), key)``).

    ``action_noise`` σ > 0: the window's actions are ``tanh(MLP_θ(o) + σ ε)``,
    ``ε ~ N(0, I)`` drawn afresh every step (the reparameterised exploration of
    Xu et al.'s stochastic actor, σ fixed); the gradient flows through the
    MLP's output. Evaluation takes the mean action ``tanh(MLP_θ(o))``.

    ``iteration(carry, key) -> (carry, info)``: one actor step and the critic's
    steps; ``carry = (actor, critic, target, actor_opt, critic_opt, stats,
    state)``; ``info``: the actor loss, its gradient norm, the critic loss and
    the window's steps (``{"ended": (H, N), name: (H, N)}``, the violations)."""
    episode_steps = env.task_env.episode_steps
    step = jax.vmap(env.step)
    restart = restarter(env, num_envs)
    discounts = gamma ** np.arange(horizon)

    def act(actor, obs, key):
        if action_noise == 0.0:
            return policy(actor, obs)
        eps = jax.random.normal(key, (num_envs, env.action_size), obs.dtype)
        return jnp.tanh(mlp(actor, obs) + action_noise * eps)

    def window(actor, target, stats, state, key):
        def body(carry, k):
            s, alive = carry
            s = step(s, act(actor, normalize(stats, s.obs), k))
            ended = episode_ended(s, episode_steps)
            steps = violation_metrics(s.metrics)
            return (s, alive * (1.0 - ended)), (s.reward * alive, s.obs, ended, alive, jax.lax.stop_gradient(steps))

        alive0 = jnp.ones(num_envs, state.reward.dtype)
        keys = jax.random.split(key, horizon)
        (state, alive), (rewards, obs, ended, alive_t, steps) = jax.lax.scan(body, (state, alive0), keys)
        tail = value(target, normalize(stats, state.obs)) * alive
        ret = jnp.sum(jnp.asarray(discounts, rewards.dtype)[:, None] * rewards, axis=0) + gamma**horizon * tail
        loss = -jnp.mean(ret) / horizon
        return loss, (state, rewards, obs, ended, alive_t, steps)

    def critic_loss(critic, stats, obs, targets, mask):
        v = value(critic, normalize(stats, obs))
        return jnp.sum(mask * (v - targets) ** 2) / jnp.maximum(jnp.sum(mask), 1.0)

    @jax.jit
    def iteration(carry, key):
        actor, critic, target, actor_opt, critic_opt, stats, state = carry
        k_reset, k_perm = jax.random.split(key)
        k_noise = jax.random.fold_in(key, 1)  # (apart, so that σ = 0 draws the streams it always drew)
        state = jax.lax.stop_gradient(restart(state, k_reset))
        start_obs = state.obs
        (loss, (state, rewards, obs, ended, alive, steps)), grad = jax.value_and_grad(window, has_aux=True)(
            actor, target, stats, state, k_noise
        )
        finite = jnp.all(jnp.array([jnp.all(jnp.isfinite(g)) for g in jax.tree.leaves(grad)]))
        grad = jax.tree.map(lambda g: jnp.where(finite, g, 0.0), grad)  # a non-finite window is skipped
        grad_norm = optax.global_norm(grad)
        updates, actor_opt = actor_optimizer.update(grad, actor_opt, actor)
        actor = optax.apply_updates(actor, updates)
        # the critic: TD(λ) targets of the window under the target critic
        rewards, obs, ended, alive = jax.lax.stop_gradient((rewards, obs, ended, alive))
        all_obs = jnp.concatenate([start_obs[None], obs])  # o_0 … o_H
        values = value(target, normalize(stats, all_obs))
        targets = lambda_returns(rewards, values, ended, gamma, lam)
        flat = lambda a: a.reshape((horizon * num_envs,) + a.shape[2:])
        data = (flat(all_obs[:-1]), flat(targets), flat(alive))

        def critic_step(c, k):
            critic, critic_opt = c
            perm = jax.random.permutation(k, horizon * num_envs).reshape(critic_minibatches, -1)

            def minibatch(c, idx):
                critic, critic_opt = c
                lc, g = jax.value_and_grad(critic_loss)(critic, stats, *(a[idx] for a in data))
                upd, critic_opt = critic_optimizer.update(g, critic_opt, critic)
                return (optax.apply_updates(critic, upd), critic_opt), lc

            (critic, critic_opt), lc = jax.lax.scan(minibatch, (critic, critic_opt), perm)
            return (critic, critic_opt), jnp.mean(lc)

        (critic, critic_opt), lcs = jax.lax.scan(
            critic_step, (critic, critic_opt), jax.random.split(k_perm, critic_iterations)
        )
        target = jax.tree.map(lambda t, c: target_alpha * t + (1.0 - target_alpha) * c, target, critic)
        stats = update_normalizer(stats, all_obs)
        steps = dict(steps, ended=ended)
        carry = (actor, critic, target, actor_opt, critic_opt, stats, state)
        return carry, {"actor_loss": loss, "grad_norm": grad_norm, "critic_loss": lcs[-1], "steps": steps}

    evaluate = evaluator(env, num_eval_envs, lambda p, obs: policy(p[0], normalize(p[1], obs)))
    batch_reset = jax.jit(lambda key: jax.vmap(env.reset)(jax.random.split(key, num_envs)))
    return batch_reset, iteration, evaluate


def optimizers(
    actor_learning_rate: float,
    critic_learning_rate: float,
    iterations: int,
    critic_steps: int,
    max_grad_norm: float,
    learning_rate_decay: str = "constant",
):
    """``(actor, critic)`` optax optimizers: Adam (β 0.7, 0.95), the actor's
    gradient clipped to ``max_grad_norm`` first. ``learning_rate_decay``
    ``"constant"``, or ``"linear"``: each rate falls linearly from its value to
    zero over the ``iterations`` (the critic takes ``critic_steps`` steps an
    iteration), as in Xu et al."""
    if learning_rate_decay not in ("constant", "linear"):
        raise ConfigurationError(f"learning_rate_decay must be 'constant' or 'linear', got {learning_rate_decay!r}")
    rate = lambda lr, steps: lr if learning_rate_decay == "constant" else optax.linear_schedule(lr, 0.0, steps)
    actor = optax.chain(
        optax.clip_by_global_norm(max_grad_norm), optax.adam(rate(actor_learning_rate, iterations), b1=0.7, b2=0.95)
    )
    critic = optax.adam(rate(critic_learning_rate, iterations * critic_steps), b1=0.7, b2=0.95)
    return actor, critic


def train(
    env_name: str,
    seed: int = 0,
    env_kwargs: dict | None = None,
    num_envs: int = 32,
    horizon: int = 25,
    iterations: int = 200,
    actor_learning_rate: float = 2e-3,
    critic_learning_rate: float = 2e-3,
    gamma: float = 0.99,
    lam: float = 0.95,
    critic_iterations: int = 8,
    critic_minibatches: int = 4,
    target_alpha: float = 0.2,
    hidden: tuple[int, ...] = (64, 64),
    max_grad_norm: float = 1.0,
    learning_rate_decay: str = "constant",
    action_noise: float = 0.0,
    num_eval_envs: int = 64,
    num_evals: int = 11,
    progress: bool = True,
    on_eval=None,
    label: str | None = None,
) -> dict:
    """Train one policy by SHAC (module docstring).

    ``num_evals`` evaluations, evenly spaced over the ``iterations`` (the first
    before any update, the last after the last); ``on_eval`` is called after every
    one with the record so far. ``learning_rate_decay``: :func:`optimizers`;
    ``action_noise``: :func:`make_functions`.

    Returns:
        A record like :func:`qpjax.envs.apg.train`'s (``trainer`` ``"shac"``, the
        settings under ``shac``), its ``curve`` entries also with the mean actor
        loss and critic loss since the previous evaluation."""
    if (horizon * num_envs) % critic_minibatches:
        raise ConfigurationError(
            f"the critic's minibatches split the window's horizon * num_envs = {horizon * num_envs} "
            f"samples evenly: critic_minibatches={critic_minibatches} does not divide it "
            f"(choose horizon, num_envs and critic_minibatches so that it does)"
        )
    env = envs.make_core(env_name, **(env_kwargs or {}))
    key = jax.random.PRNGKey(seed)
    key, k_actor, k_critic, k_reset = jax.random.split(key, 4)
    obs_size = env.observation_size
    actor = init_policy(k_actor, (obs_size, *hidden, env.action_size))
    critic = init_policy(k_critic, (obs_size, *hidden, 1), last_scale=1.0)
    actor_optimizer, critic_optimizer = optimizers(
        actor_learning_rate,
        critic_learning_rate,
        iterations,
        critic_iterations * critic_minibatches,
        max_grad_norm,
        learning_rate_decay,
    )
    reset, iteration, evaluate = make_functions(
        env,
        horizon,
        num_envs,
        num_eval_envs,
        gamma,
        lam,
        actor_optimizer,
        critic_optimizer,
        critic_iterations,
        critic_minibatches,
        target_alpha,
        action_noise,
    )
    state = reset(k_reset)
    stats = update_normalizer(init_normalizer(obs_size, state.obs.dtype), state.obs)
    carry = (actor, critic, critic, actor_optimizer.init(actor), critic_optimizer.init(critic), stats, state)

    def iterate(k):
        nonlocal carry
        carry, info = iteration(carry, k)
        return info

    settings = {
        "num_envs": num_envs,
        "horizon": horizon,
        "iterations": iterations,
        "actor_learning_rate": actor_learning_rate,
        "critic_learning_rate": critic_learning_rate,
        "gamma": gamma,
        "lambda": lam,
        "critic_iterations": critic_iterations,
        "critic_minibatches": critic_minibatches,
        "target_alpha": target_alpha,
        "hidden": list(hidden),
        "max_grad_norm": max_grad_norm,
        "learning_rate_decay": learning_rate_decay,
        "action_noise": action_noise,
    }
    return run_training(
        trainer="shac",
        env_name=env_name,
        env_kwargs=env_kwargs,
        seed=seed,
        label=label,
        settings=settings,
        key=key,
        iterations=iterations,
        steps_per_iteration=num_envs * horizon,
        num_evals=num_evals,
        evaluate=lambda k: evaluate((carry[0], carry[5]), k),
        iterate=iterate,
        progress=progress,
        on_eval=on_eval,
    )
