"""The learning pipelines: a tiny brax PPO run through the QP action layer in two
processes, the differentiable-tuning and APG gradients against central finite
differences."""

import json
import os
import socket
import subprocess
import sys
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from qpjax import envs
from qpjax.envs import training
from qpjax.envs import tuning as tune_gains

pytestmark = pytest.mark.slow  # compile-heavy: the full suite only (`pytest -m "not slow"` skips it)


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("localhost", 0))
        return s.getsockname()[1]


def test_two_processes_train_one_ppo_policy_through_the_action_layer():
    """jax.distributed on localhost, one CPU device per process: brax's PPO splits the
    envs over both and averages the gradients, so both end with the same policy."""
    script = Path(__file__).resolve().parent / "scripts" / "distributed_ppo.py"
    env = dict(os.environ, JAX_PLATFORMS="cpu")
    port = str(_free_port())
    procs = [
        subprocess.Popen(
            [sys.executable, str(script), port, str(i)],
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
            env=env,
        )
        for i in range(2)
    ]
    outs = [p.communicate(timeout=900) for p in procs]
    for p, (out, err) in zip(procs, outs):
        assert p.returncode == 0, out[-3000:] + err[-3000:]
    tagged = ("PARAMS ", "DEVICES ", "CURVE ")
    lines = [dict(ln.split(" ", 1) for ln in out.splitlines() if ln.startswith(tagged)) for out, _ in outs]
    assert [ln["DEVICES"] for ln in lines] == ["2 1", "2 1"]
    # brax draws each process's envs from its own key (fold_in(process_id)): the
    # parameters agree only if every update averaged the gradients of both
    assert lines[0]["PARAMS"] == lines[1]["PARAMS"]
    curve = json.loads(lines[0]["CURVE"])  # brax evaluates on process 0 only
    assert json.loads(lines[1]["CURVE"]) == []
    # one evaluation, after training (brax compiles its evaluator a second time for
    # the initial eval's parameters, ~40 s on CI's CPU, so the tiny config skips it)
    assert len(curve) == 1
    assert curve[-1]["step"] >= training.CONFIGS["tiny"]["num_timesteps"]
    assert np.isfinite(curve[-1]["reward"]) and np.isfinite(curve[-1]["position_error"])
    assert 0.0 <= curve[-1]["success"] <= 1.0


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
    loss, grad, *_ = loss_and_grad(params, state, key)
    rng = np.random.default_rng(0)
    direction = jax.tree.map(lambda a: jnp.asarray(rng.normal(size=a.shape)), params)
    h = 1e-5
    at = lambda t: float(loss_and_grad(jax.tree.map(lambda p, d: p + t * d, params, direction), state, key)[0])
    fd = (at(h) - at(-h)) / (2 * h)
    analytic = sum(float(jnp.sum(g * d)) for g, d in zip(jax.tree.leaves(grad), jax.tree.leaves(direction)))
    assert np.isfinite(float(loss)) and abs(fd) > 1e-3
    np.testing.assert_allclose(analytic, fd, rtol=1e-3)


def test_apg_arm_rollout_gradient_matches_finite_differences():
    """The analytic policy gradient of a 4-step window of the 3-joint arm through
    MJX's dynamics (no constraint solver: ``differentiable=True``), the twist
    layer's two-level hierarchy with its joint and torque limits, and the
    policy (float64), against a central difference along a random direction,
    at two policies: one whose twists the limits leave alone and one whose
    twists drive both arms' joints to the velocity limit on two of the four
    steps (active rows; the actions 0.1–0.4, tanh far from saturation)."""
    from qpjax.envs import apg

    env = envs.make_core(
        "ArmReachTwist", robot="arm3", differentiable=True, episode_seconds=0.04, layer_kwargs={"max_linear": 5.0}
    )  # 5 m/s at a full action asks more than the 2 rad/s joints give
    reset, loss_and_grad, _ = apg.make_functions(env, horizon=4, num_envs=2, num_eval_envs=2)
    params = apg.init_policy(jax.random.PRNGKey(0), (env.observation_size, 16, env.action_size), jnp.float64)
    state = reset(jax.random.PRNGKey(1))
    key = jax.random.PRNGKey(2)
    rng = np.random.default_rng(0)
    direction = jax.tree.map(lambda a: jnp.asarray(rng.normal(size=a.shape)), params)
    for scale in (3.0, 60.0):
        p = list(params)
        p[-1] = (params[-1][0] * scale, params[-1][1])  # actions of order 0.01 (at 60: 0.1–0.4)
        loss, grad, *_ = loss_and_grad(p, state, key)
        h = 1e-6
        at = lambda t, p=p: float(loss_and_grad(jax.tree.map(lambda a, d: a + t * d, p, direction), state, key)[0])
        fd = (at(h) - at(-h)) / (2 * h)
        analytic = sum(float(jnp.sum(g * d)) for g, d in zip(jax.tree.leaves(grad), jax.tree.leaves(direction)))
        assert np.isfinite(float(loss)) and abs(fd) > 1e-3, (scale, fd)
        np.testing.assert_allclose(analytic, fd, rtol=1e-4, err_msg=f"policy scale {scale}")
