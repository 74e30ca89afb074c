"""The learning pipelines: a tiny brax PPO run through the QP action layer, and
the differentiable-tuning gradient against central finite differences."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from qpjax import envs
from qpjax.envs import training
from qpjax.envs import tuning as tune_gains

pytestmark = pytest.mark.slow  # compile-heavy: the full suite only (`pytest -m "not slow"` skips it)


def test_tiny_ppo_through_the_action_layer_runs():
    record = training.train(
        "AUVStationKeepingWrench", "tiny", seed=0, env_kwargs={"episode_seconds": 0.2}, progress=False
    )
    # one evaluation, after training (brax compiles its evaluator a second time for
    # the initial eval's parameters, ~40 s on CI's CPU, so the tiny config skips it)
    assert len(record["curve"]) == 1
    assert record["curve"][-1]["step"] >= training.CONFIGS["tiny"]["num_timesteps"]
    for c in record["curve"]:
        assert np.isfinite(c["reward"]) and np.isfinite(c["position_error"])
        assert 0.0 <= c["success"] <= 1.0


def test_tuning_gradient_matches_finite_differences():
    setup = tune_gains.Setup("arm3", seconds=0.1)  # 10 control steps, 3-joint arm, float64
    value_and_grad = jax.jit(jax.value_and_grad(lambda th: tune_gains.rollout_cost(th, setup)))
    theta = tune_gains.initial_theta().astype(jnp.float64) + jnp.array([0.0, -0.5, 0.2, 0.3])
    cost, grad = value_and_grad(theta)
    assert np.isfinite(float(cost))
    h = 1e-4
    fd = np.array([(value_and_grad(theta + h * e)[0] - value_and_grad(theta - h * e)[0]) / (2 * h) for e in jnp.eye(4)])
    grad = np.asarray(grad)
    # gain and feed-forward move the tip; posture acts in a null space the 3-row task leaves empty
    assert abs(fd[0]) > 0.1 and abs(fd[3]) > 0.1
    np.testing.assert_allclose(grad, fd, rtol=0.02, atol=1e-6)


def test_apg_window_gradient_matches_finite_differences():
    """The analytic policy gradient of a 3-step window through MJX and the QP
    action layer (float64) against a central difference along a random direction."""
    from qpjax.envs import apg

    env = envs.make_core(
        "AUVStationKeepingTwist", episode_seconds=0.3, control_dt=0.1, layer_kwargs={"time_constant": 0.1}
    )
    reset, loss_and_grad, _ = apg.make_functions(env, horizon=3, num_envs=2, num_eval_envs=2)
    params = apg.init_policy(jax.random.PRNGKey(0), (env.observation_size, 16, env.action_size), jnp.float64)
    params[-1] = (params[-1][0] * 100.0, params[-1][1])  # actions of order 0.1–1, away from 0
    state = reset(jax.random.PRNGKey(1))
    key = jax.random.PRNGKey(2)
    loss, grad, _ = loss_and_grad(params, state, key)
    rng = np.random.default_rng(0)
    direction = jax.tree.map(lambda a: jnp.asarray(rng.normal(size=a.shape)), params)
    h = 1e-5
    at = lambda t: float(loss_and_grad(jax.tree.map(lambda p, d: p + t * d, params, direction), state, key)[0])
    fd = (at(h) - at(-h)) / (2 * h)
    analytic = sum(float(jnp.sum(g * d)) for g, d in zip(jax.tree.leaves(grad), jax.tree.leaves(direction)))
    assert np.isfinite(float(loss)) and abs(fd) > 1e-3
    np.testing.assert_allclose(analytic, fd, rtol=1e-3)
