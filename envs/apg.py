"""Analytic policy gradient through the physics and the QP action layer.

The policy is an MLP ``π_θ(o) = tanh(MLP_θ(o))``. One iteration
rolls ``num_envs`` envs ``horizon`` control steps forward from where the last
iteration left them (an env whose episode ended starts a new one), and follows
the gradient of the mean return of that window::

    L(θ) = −(1 / N) Σ_envs Σ_{t < H} r_t(θ),    θ ← Adam(∇_θ L)

``∇_θ L`` is exact reverse mode through every MJX step and every QP of the
action layer's hierarchy (:mod:`qpjax.solver.qp`'s active-set gradient); the
window's start state is a constant (short-horizon truncation, as in brax's
APG trainer and SHAC). Evaluation runs the policy on ``num_eval_envs`` fresh
episodes; success is the env's ``metrics["success"]`` at the last step, as in
:mod:`qpjax.envs.training`'s PPO evaluation, so the two are compared on one scale.
"""

from __future__ import annotations

import time
import warnings

import jax
import jax.numpy as jnp
import numpy as np
import optax

from qpjax import envs
from qpjax.envs.brax_training import ViolationCounter
from qpjax.envs.common import violation_metrics


def init_policy(key, sizes: tuple[int, ...], dtype=jnp.float32, last_scale: float = 0.01) -> list:
    """MLP parameters ``[(W, b), …]`` for layer sizes ``(obs, hidden…, out)``:
    LeCun-normal weights, zero biases, the last layer scaled by ``last_scale``
    (0.01: a policy's first actions are near 0)."""
    params = []
    keys = jax.random.split(key, len(sizes) - 1)
    for i, (k, m, n) in enumerate(zip(keys, sizes[:-1], sizes[1:])):
        scale = (last_scale if i == len(sizes) - 2 else 1.0) / np.sqrt(m)
        params.append((scale * jax.random.normal(k, (m, n), dtype), jnp.zeros((n,), dtype)))
    return params


def mlp(params: list, x: jax.Array) -> jax.Array:
    """The MLP with swish hidden layers and a linear output, ``(…, i) -> (…, o)``."""
    h = x
    for W, b in params[:-1]:
        h = jax.nn.swish(h @ W + b)
    W, b = params[-1]
    return h @ W + b


def policy(params: list, obs: jax.Array) -> jax.Array:
    """``tanh(MLP(obs))``; ``obs (…, o) -> action (…, a)``."""
    return jnp.tanh(mlp(params, obs))


def episode_ended(state, episode_steps: int) -> jax.Array:
    """Per env, whether its episode is over: its time is up or its physics diverged."""
    return (state.info["t"] >= episode_steps) | (state.done > 0)


def restarter(env, num_envs: int):
    """``restart(state, key) -> state``: each of the ``num_envs`` envs whose episode
    ended (or whose physics diverged) replaced by a fresh one."""
    episode_steps = env.task_env.episode_steps
    reset = jax.vmap(env.reset)

    def restart(state, key):
        fresh = reset(jax.random.split(key, num_envs))
        over = episode_ended(state, episode_steps)
        return jax.tree.map(lambda a, b: jnp.where(over.reshape(over.shape + (1,) * (a.ndim - 1)), a, b), fresh, state)

    return restart


def evaluator(env, num_eval_envs: int, act):
    """``evaluate(params, key) -> (success rate, mean position error)``, jitted: the
    policy ``act(params, obs) -> action`` on ``num_eval_envs`` fresh episodes, success
    at the last step."""
    reset, step = jax.vmap(env.reset), jax.vmap(env.step)
    episode_steps = env.task_env.episode_steps

    @jax.jit
    def evaluate(params, key):
        s = reset(jax.random.split(key, num_eval_envs))

        def body(s, _):
            s = step(s, act(params, s.obs))
            return s, s.metrics["position_error"]

        s, errors = jax.lax.scan(body, s, None, episode_steps)
        return jnp.mean(s.metrics["success"]), jnp.mean(errors)

    return evaluate


def progress_bar(total: int, desc: str, progress: bool):
    """A tqdm bar over ``total`` env steps, or None without ``progress``."""
    if not progress:
        return None
    from tqdm import tqdm  # the rl extra: only where a progress bar is asked for

    return tqdm(total=total, desc=desc, unit="step")


def warn_if_zero(trainer: str, env_name: str, grad_norm: float) -> None:
    """Warn where the first window's policy gradient is exactly zero."""
    if grad_norm == 0.0:
        warnings.warn(
            f"{trainer} on {env_name}: the first window's policy gradient is exactly zero (or was not finite and "
            "skipped); reverse mode through MJX's constraint solver passes none (ArmReach: differentiable=True)",
            stacklevel=3,
        )


def run_training(
    *,
    trainer: str,
    env_name: str,
    env_kwargs: dict | None,
    seed: int,
    label: str | None,
    settings: dict,
    key: jax.Array,
    iterations: int,
    steps_per_iteration: int,
    num_evals: int,
    evaluate,
    iterate,
    progress: bool,
    on_eval,
) -> dict:
    """The first-order trainers' loop and record.

    ``iterations`` calls of ``iterate(key) -> info``: ``info["steps"]`` the
    window's steps (``{"ended": (H, N), name: (H, N)}``, counted by a
    :class:`~qpjax.envs.brax_training.ViolationCounter`), ``info["grad_norm"]``
    the actor gradient's norm (a warning where the first is zero), other
    scalars diagnostics averaged into the next evaluation's curve entry.
    ``num_evals`` calls of ``evaluate(key) -> (success rate, mean position
    error)``, evenly spaced (the first before any update, the last after the
    last); ``on_eval`` gets the record after every one. The record is
    :func:`train`'s, its settings under ``trainer``."""
    counter = ViolationCounter()
    eval_at = set(np.linspace(0, iterations, num_evals).round().astype(int).tolist())
    curve, diagnostics, t0 = [], [], time.perf_counter()
    bar = progress_bar(iterations * steps_per_iteration, label or f"{trainer.upper()} {env_name}", progress)

    def record(finished=True):
        return {
            "label": label or f"{trainer}-{env_name}",
            "env": env_name,
            "env_kwargs": env_kwargs or {},
            "trainer": trainer,
            "seed": seed,
            trainer: settings,
            "curve": list(curve),
            "violations": counter.summary(),
            "wall_s": time.perf_counter() - t0,
            "finished": finished,
        }

    for it in range(iterations + 1):
        if it in eval_at:
            key, k_eval = jax.random.split(key)
            success, error = evaluate(k_eval)
            point = {
                "step": it * steps_per_iteration,
                "wall_s": time.perf_counter() - t0,
                "success": float(success),
                "position_error": float(error),
            }
            point.update({k: float(np.mean([d[k] for d in diagnostics])) for k in (diagnostics or [{}])[0]})
            diagnostics.clear()
            curve.append(point)
            if bar is not None:
                bar.set_postfix(success=f"{point['success']:.2f}")
            if on_eval is not None:
                on_eval(record(finished=False))
        if it == iterations:
            break
        key, k_it = jax.random.split(key)
        info = jax.device_get(iterate(k_it))
        steps = info.pop("steps")
        counter.add_steps(steps.pop("ended"), steps)
        if it == 0:
            warn_if_zero(trainer.upper(), env_name, float(info["grad_norm"]))
        diagnostics.append(info)
        if bar is not None:
            bar.update(steps_per_iteration)
    if bar is not None:
        bar.close()
    return record()


def make_functions(env, horizon: int, num_envs: int, num_eval_envs: int):
    """``(reset, loss_and_grad, evaluate)``, jitted: the batched reset, the window's
    loss with its gradient, the carried states and the window's steps
    (``{"ended": (H, N), name: (H, N)}``: an episode ended there, and the env's
    hard-limit violations), and the deterministic evaluation's success rate and
    mean position error."""
    episode_steps = env.task_env.episode_steps
    step = jax.vmap(env.step)
    restart = restarter(env, num_envs)

    def window(params, state):
        def body(s, _):
            s = step(s, policy(params, s.obs))
            steps = dict(violation_metrics(s.metrics), ended=episode_ended(s, episode_steps))
            return s, (s.reward, jax.lax.stop_gradient(steps))

        state, (rewards, steps) = jax.lax.scan(body, state, None, horizon)
        return -jnp.mean(jnp.sum(rewards, axis=0)), (state, steps)

    @jax.jit
    def loss_and_grad(params, state, key):
        state = jax.lax.stop_gradient(restart(state, key))
        (loss, (state, steps)), grad = jax.value_and_grad(window, has_aux=True)(params, state)
        finite = jnp.all(jnp.array([jnp.all(jnp.isfinite(g)) for g in jax.tree.leaves(grad)]))
        grad = jax.tree.map(lambda g: jnp.where(finite, g, 0.0), grad)  # a non-finite window is skipped
        return loss, grad, state, steps

    batch_reset = jax.jit(lambda key: jax.vmap(env.reset)(jax.random.split(key, num_envs)))
    return batch_reset, loss_and_grad, evaluator(env, num_eval_envs, policy)


def train(
    env_name: str,
    seed: int = 0,
    env_kwargs: dict | None = None,
    num_envs: int = 64,
    horizon: int = 25,
    iterations: int = 200,
    learning_rate: float = 1e-3,
    hidden: tuple[int, ...] = (64, 64),
    max_grad_norm: float = 1.0,
    num_eval_envs: int = 64,
    num_evals: int = 11,
    progress: bool = True,
    on_eval=None,
    label: str | None = None,
) -> dict:
    """Train one policy by analytic policy gradient.

    ``num_evals`` evaluations, evenly spaced over the ``iterations`` (the first
    before any update, the last after the last); ``on_eval`` is called after every
    one with the record so far.

    Returns:
        A record like :func:`qpjax.envs.training.train`'s: ``label``, ``env``,
        ``env_kwargs``, ``trainer`` (``"apg"``), ``seed``, ``apg`` (the settings
        above); ``curve``, one entry per evaluation ``{"step", "wall_s",
        "success", "position_error", "grad_norm"}`` (env steps, seconds since the
        start, eval success rate, mean position error per step, the mean policy
        gradient norm since the previous evaluation); ``wall_s``, seconds from the
        start to the return (or to the evaluation, for ``on_eval``'s records);
        ``finished`` (``False`` in ``on_eval``'s records); ``violations``, the
        training episodes' hard-limit violations (as PPO's). Nothing is read off the
        curve here (``benchmarks.learning_curves.read_off``)."""
    env = envs.make_core(env_name, **(env_kwargs or {}))
    key = jax.random.PRNGKey(seed)
    key, k_init, k_reset = jax.random.split(key, 3)
    params = init_policy(k_init, (env.observation_size, *hidden, env.action_size))
    optimizer = optax.chain(optax.clip_by_global_norm(max_grad_norm), optax.adam(learning_rate))
    opt_state = optimizer.init(params)
    reset, loss_and_grad, evaluate = make_functions(env, horizon, num_envs, num_eval_envs)
    state = reset(k_reset)

    def iterate(k):
        nonlocal params, opt_state, state
        loss, grad, state, steps = loss_and_grad(params, state, k)
        updates, opt_state = optimizer.update(grad, opt_state, params)
        params = optax.apply_updates(params, updates)
        return {"steps": steps, "grad_norm": optax.global_norm(grad)}

    settings = {
        "num_envs": num_envs,
        "horizon": horizon,
        "iterations": iterations,
        "learning_rate": learning_rate,
        "hidden": list(hidden),
        "max_grad_norm": max_grad_norm,
    }
    return run_training(
        trainer="apg",
        env_name=env_name,
        env_kwargs=env_kwargs,
        seed=seed,
        label=label,
        settings=settings,
        key=key,
        iterations=iterations,
        steps_per_iteration=num_envs * horizon,
        num_evals=num_evals,
        evaluate=lambda k: evaluate(params, k),
        iterate=iterate,
        progress=progress,
        on_eval=on_eval,
    )
