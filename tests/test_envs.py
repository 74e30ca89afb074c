"""Environments, the QP action layer and the Gymnasium faces.

References: Gymnasium's ``check_env``; C MuJoCo (``mj_objectVelocity``) for the
end-effector twist the action layer produces; the unbatched step for the
batched one; a second run under the same seed for determinism."""

import gymnasium
import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env
from mujoco import mjx

import qpjax
from qpjax import envs

pytestmark = pytest.mark.slow  # compile-heavy: the full suite only (`pytest -m "not slow"` skips it)

_gym = {}


def gym_env(env_id, **kwargs):
    """One GymEnv per id for the module (its jitted reset/step are reused)."""
    key = (env_id, tuple(sorted(kwargs.items())))
    if key not in _gym:
        _gym[key] = gymnasium.make(env_id, **kwargs).unwrapped
    return _gym[key]


@pytest.mark.parametrize("env_id", envs.IDS)
def test_check_env(env_id):
    env = gym_env(env_id)
    check_env(env, skip_render_check=True)
    obs, info = env.reset(seed=3)
    assert obs.shape == env.observation_space.shape and obs.dtype == np.float32
    assert np.all(np.isfinite(obs))
    obs, reward, terminated, truncated, info = env.step(env.action_space.sample())
    assert np.isfinite(reward) and not terminated and not truncated
    assert set(info) >= {"position_error", "orientation_error", "success"}


def test_render_rgb_array():
    env = envs.GymEnv(gym_env("qpjax/ArmReach-v0").core, render_mode="rgb_array")  # reuses the compiled core
    env.reset(seed=0)
    img = env.render()
    env.close()
    assert img.shape == (240, 320, 3) and img.dtype == np.uint8
    assert img.std() > 5  # the arm is drawn, not a blank frame


@pytest.mark.slow
def test_render_is_quiet_and_exits_cleanly_without_close(python_process):
    """Rendering prints no MuJoCo warning (the frame is C MuJoCo's forward of the
    state, not MJX's derived fields), and a process that never calls close()
    exits without a teardown traceback."""
    code = (
        "import qpjax, qpjax.envs, gymnasium as gym\n"
        "env = gym.make('qpjax/ArmReach-v0', render_mode='rgb_array')\n"
        "env.reset(seed=0)\n"
        "print('frame', env.render().std() > 5)\n"
    )
    out = python_process(code)
    assert "frame True" in out.stdout
    assert "WARNING" not in out.stdout + out.stderr and "Traceback" not in out.stderr, out.stdout + out.stderr


def test_vector_env_autoreset_and_determinism():
    venv = gymnasium.make_vec("qpjax/AUVStationKeeping-v0", num_envs=3, episode_seconds=0.06)  # 3 steps
    assert venv.metadata["autoreset_mode"] == gymnasium.vector.AutoresetMode.SAME_STEP
    obs0, _ = venv.reset(seed=5)
    assert isinstance(obs0, jax.Array) and obs0.shape == (3, 24)
    actions = jnp.asarray(np.random.default_rng(0).uniform(-1, 1, (3, 8)))
    trace = []
    for k in range(3):
        obs, reward, terminated, truncated, info = venv.step(actions)
        assert isinstance(obs, jax.Array) and reward.shape == (3,) and terminated.shape == (3,)
        trace.append(np.asarray(obs))
        assert bool(jnp.all(truncated)) == (k == 2) and not bool(jnp.any(terminated))
    # the episodes ended at the third step: new first observations, the last ones in final_obs
    assert bool(jnp.all(info["_final_obs"]))
    np.testing.assert_allclose(np.asarray(obs[:, -1]), 1.0)  # remaining fraction of a fresh episode
    np.testing.assert_allclose(np.asarray(info["final_obs"][:, -1]), 0.0, atol=1e-12)
    assert not np.allclose(np.asarray(obs[:, :3]), np.asarray(obs0[:, :3]))  # new targets drawn
    # the same seed gives the same trajectory; another seed another one
    again, _ = venv.reset(seed=5)
    np.testing.assert_array_equal(np.asarray(again), np.asarray(obs0))
    for k in range(3):
        obs, *_ = venv.step(actions)
        np.testing.assert_array_equal(np.asarray(obs), trace[k])
    other, _ = venv.reset(seed=6)
    assert not np.allclose(np.asarray(other), np.asarray(obs0))


@pytest.fixture(scope="module")
def arm_twist():
    env = gym_env("qpjax/ArmReachTwist-v0")
    return env.core, env._step, env._reset


def tcp_twist_c(core, data):
    """The TCP's world-frame twist ``[v; ω]`` from C MuJoCo."""
    m = core.model
    d = mjx.get_data(m, data)
    mujoco.mj_forward(m, d)
    out = np.zeros(6)
    mujoco.mj_objectVelocity(m, d, mujoco.mjtObj.mjOBJ_SITE, core.env.site, out, 0)
    return np.concatenate([out[3:], out[:3]]), d.site_xpos[core.env.site].copy()


def test_zero_twist_holds_the_arm(arm_twist):
    core, step, reset = arm_twist
    s = reset(jax.random.PRNGKey(1))
    _, p0 = tcp_twist_c(core, s.pipeline_state)
    for _ in range(20):
        s = step(s, jnp.zeros(6, jnp.float32))
    twist, p = tcp_twist_c(core, s.pipeline_state)
    assert np.linalg.norm(p - p0) < 1e-3  # under gravity, with the bias compensated in the command
    assert np.linalg.norm(twist) < 1e-2
    assert float(s.metrics["qp_solved"]) == 1.0


def test_constant_twist_moves_the_tcp_at_that_twist(arm_twist):
    core, step, reset = arm_twist
    s = reset(jax.random.PRNGKey(2))
    a = jnp.array([0.2, -0.1, 0.1, 0.0, 0.0, 0.1], jnp.float32)
    target = np.asarray(a) * core.layer.scale  # 0.1, -0.05, 0.05 m/s; 0.15 rad/s about z
    for _ in range(10):  # 0.1 s to settle
        s = step(s, a)
    _, p0 = tcp_twist_c(core, s.pipeline_state)
    for _ in range(10):
        s = step(s, a)
    twist, p = tcp_twist_c(core, s.pipeline_state)
    np.testing.assert_allclose(twist, target, atol=0.05 * np.linalg.norm(target))
    np.testing.assert_allclose((p - p0) / 0.1, target[:3], atol=0.05 * np.linalg.norm(target[:3]))


def test_nan_action_gives_status_and_safe_command(arm_twist):
    core, step, reset = arm_twist
    s = reset(jax.random.PRNGKey(3))
    s = step(s, jnp.full(6, jnp.nan, jnp.float32))
    assert int(s.info["qp_status"]) == int(qpjax.Status.NO_SOLUTION)
    assert float(s.metrics["qp_solved"]) == 0.0
    assert np.all(np.isfinite(np.asarray(s.obs))) and np.isfinite(float(s.reward))
    # the fallback is zero joint velocity with gravity compensation: the arm stays at rest
    assert np.max(np.abs(np.asarray(s.pipeline_state.qvel))) < 1e-3


def test_arm3_position_reach_through_the_layer():
    """ArmReach("arm3"): a 13-entry observation that is C MuJoCo's tip position and
    error, 3 twist actions, and the tip moving at the commanded linear velocity."""
    env = gym_env("qpjax/ArmReachTwist-v0", robot="arm3")
    core, step, reset = env.core, env._step, env._reset
    assert (core.observation_size, core.action_size) == (13, 3)
    s = reset(jax.random.PRNGKey(4))
    a = jnp.array([-0.1, 0.1, 0.1], jnp.float32)  # in, sideways and up: away from the stretched-out singularity
    for _ in range(10):
        s = step(s, a)
    _, p0 = tcp_twist_c(core, s.pipeline_state)
    for _ in range(9):
        s = step(s, a)
    before, s = s, step(s, a)
    twist, p = tcp_twist_c(core, s.pipeline_state)
    target = np.asarray(a) * 0.5  # m/s
    np.testing.assert_allclose(twist[:3], target, atol=0.05 * np.linalg.norm(target))
    np.testing.assert_allclose((p - p0) / 0.1, target, atol=0.05 * np.linalg.norm(target))
    assert float(s.metrics["qp_solved"]) == 1.0
    # the observation is what C MuJoCo's mj_step gives for the layer's torques (site
    # position from the kinematics at the start of the last physics step, as in mj_step)
    m = core.model
    d = mjx.get_data(m, before.pipeline_state)
    d.ctrl[:] = np.asarray(jax.jit(core.layer.command)(before, a)[0])
    for _ in range(core.env.n_substeps):
        mujoco.mj_step(m, d)
    obs = np.asarray(s.obs)
    np.testing.assert_allclose(obs[:6], np.concatenate([d.qpos, d.qvel]), atol=1e-4)
    np.testing.assert_allclose(obs[6:9], d.site_xpos[core.env.site], atol=1e-5)
    np.testing.assert_allclose(obs[9:12], np.asarray(s.info["target_position"]) - d.site_xpos[core.env.site], atol=1e-5)


@pytest.mark.slow
def test_arm3_reward_with_precision_bonus_is_c_mujocos_error():
    """ArmReach("arm3", precision_bonus=w): after one step of raw torques the reward is
    ``−‖e‖ − 0.001 ‖τ/τ_max‖² + 1[‖e‖ < 1 cm] + w (1 − tanh(‖e‖ / 2 cm))`` with ``e``
    from C MuJoCo's ``mj_step`` of the same torques."""
    from qpjax.envs.arm_reach import ArmReach

    env = ArmReach("arm3", episode_seconds=0.2, precision_bonus=0.7)
    s = jax.jit(env.reset)(jax.random.PRNGKey(3))
    a = jnp.array([0.3, -0.2, 0.1], jnp.float32)
    s1 = jax.jit(env.step)(s, a)
    m = env.model
    d = mjx.get_data(m, s.pipeline_state)
    tau = np.asarray(a) * m.actuator_ctrlrange[:, 1]
    d.ctrl[:] = tau
    for _ in range(env.n_substeps):
        mujoco.mj_step(m, d)
    # the site position of the last mj_step's own kinematics (at its start), as MJX's step leaves it
    e = np.linalg.norm(np.asarray(s.info["target_position"]) - d.site_xpos[env.site])
    expected = -e - 1e-3 * np.sum((tau / m.actuator_ctrlrange[:, 1]) ** 2) + (e < 0.01) + 0.7 * (1 - np.tanh(e / 0.02))
    np.testing.assert_allclose(float(s1.reward), expected, rtol=1e-4, atol=1e-5)
    assert e > 0.02  # the bonus is not saturated here: its slope is what this checks


def test_action_wrapper_equals_task_space_env():
    """The Gymnasium ActionWrapper over the raw-thrust env steps exactly as the
    registered task-space env does."""
    raw = envs.TaskSpaceAction(gym_env("qpjax/AUVStationKeeping-v0"), envs.AUVVelocityLayer, mode="velocity")
    task = gym_env("qpjax/AUVStationKeepingTwist-v0")
    a = np.array([0.3, -0.2, 0.1, 0.4], np.float32)
    o1, _ = raw.reset(seed=11)
    o2, _ = task.reset(seed=11)
    np.testing.assert_array_equal(o1, o2)
    for _ in range(3):
        o1, r1, *_, i1 = raw.step(a)
        o2, r2, *_, i2 = task.step(a)
    np.testing.assert_allclose(o1, o2, rtol=1e-5, atol=1e-6)
    assert i1["qp_status"] == i2["qp_status"] == int(qpjax.Status.SOLUTION_FOUND)


def test_vector_action_wrapper_equals_the_layer_env_step():
    """TaskSpaceVectorAction over the raw-thrust vector env applies, per env, the
    thrusts that the task-space core env's own step applies: the batched layer
    equals the unbatched one."""
    venv = gymnasium.make_vec("qpjax/AUVStationKeeping-v0", num_envs=3)  # the twist env's episode length
    wrapped = envs.TaskSpaceVectorAction(venv, envs.AUVVelocityLayer, mode="velocity")
    assert wrapped.action_space.shape == (3, 4)
    wrapped.reset(seed=9)
    before = venv.unwrapped.state
    a = jnp.asarray(np.random.default_rng(1).uniform(-1, 1, (3, 4)), jnp.float32)
    obs, reward, terminated, truncated, info = wrapped.step(a)
    assert np.all(np.asarray(info["qp_status"]) == int(qpjax.Status.SOLUTION_FOUND))
    core = gym_env("qpjax/AUVStationKeepingTwist-v0")  # compiled by the check_env test
    for i in range(3):
        one = core._step(jax.tree.map(lambda x: x[i], before), a[i])
        np.testing.assert_allclose(np.asarray(obs[i]), np.asarray(one.obs), rtol=1e-6, atol=1e-8)


def test_layer_arguments_are_checked_early():
    arm = gym_env("qpjax/ArmReach-v0").core
    with pytest.raises(ValueError, match="unknown tasks \\['reach'\\]"):
        envs.ArmTwistLayer(arm, log_weights=("reach",))
    assert envs.ArmTwistLayer(arm, log_weights=("posture",)).action_size == 7
    with pytest.raises(ValueError, match="mode must be 'velocity' or 'wrench'"):
        envs.AUVVelocityLayer(gym_env("qpjax/AUVStationKeeping-v0").core, mode="thrust")
    with pytest.raises(ValueError, match="not a multiple of the model's timestep"):
        envs.ArmReach(control_dt=0.003)
    with pytest.raises(ValueError, match="unknown env 'Nope'"):
        envs.make_core("Nope")
    with pytest.raises(ValueError, match="robot must be one of \\['arm3', 'arm3_scene', 'panda'\\], got 'ur5'"):
        envs.ArmReach(robot="ur5")


def test_violation_counter_counts_clipped_thrust_over_training_episodes():
    """``AutoReset`` with a counter: per finished episode, the steps whose command
    was clipped (``saturation``): a thrust of −50 N below the ROV's −40 N range
    on every step of env 0, one raw action of 2.0 (outside [−1, 1]) in env 1."""
    from qpjax.envs.brax_training import ViolationCounter, wrap_for_brax_training

    core = envs.make_core("AUVStationKeeping", episode_seconds=0.06)  # 3 control steps
    assert core.model.actuator_ctrlrange[0].tolist() == [-40.0, 50.0]
    counter = ViolationCounter()
    wrapped = wrap_for_brax_training(core, episode_length=3, counter=counter)
    state = jax.jit(wrapped.reset)(jax.random.split(jax.random.PRNGKey(0), 2))
    step = jax.jit(wrapped.step)
    n = core.action_size
    for t in range(7):  # two episodes each, and one step of a third
        a = jnp.stack([-jnp.ones(n), jnp.zeros(n).at[2].set(2.0 if t == 4 else 0.0)])
        state = step(state, a)
    assert counter.summary() == {"episodes": 4, "steps": 12, "saturation": {"steps": 7, "episodes": 3}}
    # the third episode's first step is counted in the state, not yet in the summary
    np.testing.assert_array_equal(np.asarray(state.info["violation_steps"]["saturation"]), [1, 0])


def test_violation_counter_follows_episodes_across_windows():
    """``ViolationCounter.add_steps`` (APG's windows of 2 steps, episodes of 3):
    an episode's steps are counted once it ends, whichever window they were in."""
    from qpjax.envs.brax_training import ViolationCounter

    counter = ViolationCounter()
    # env 0 violates on steps 1 and 4 (two episodes, one each), env 1 on steps 2, 3, 4 (the first
    # episode's last step, the second's first two)
    hits = np.array([[0, 0], [1, 0], [0, 1], [0, 1], [1, 1], [0, 0]])
    ended = np.array([[t % 3 == 2] * 2 for t in range(6)])
    for w in range(3):
        counter.add_steps(ended[2 * w : 2 * w + 2], {"contact": hits[2 * w : 2 * w + 2]})
    assert counter.summary() == {"episodes": 4, "steps": 12, "contact": {"steps": 5, "episodes": 4}}
    counter.add_steps(np.zeros((1, 2), bool), {"contact": np.ones((1, 2))})  # a running episode: not yet
    assert counter.summary()["contact"] == {"steps": 5, "episodes": 4}


def test_brax_autoreset_draws_fresh_states_only_where_episodes_end():
    from qpjax.envs.brax_training import wrap_for_brax_training

    core = envs.make_core("AUVStationKeeping", episode_seconds=0.06)  # 3 control steps
    wrapped = wrap_for_brax_training(core, episode_length=3)
    keys = jax.random.split(jax.random.PRNGKey(3), 2)
    state = jax.jit(wrapped.reset)(keys)
    step = jax.jit(wrapped.step)
    action = jnp.zeros((2, core.action_size))
    targets = [np.asarray(state.info["target_position"])]
    for _ in range(3):
        reset_key = state.info["reset_key"]
        state = step(state, action)
        targets.append(np.asarray(state.info["target_position"]))
    np.testing.assert_array_equal(targets[1], targets[0])  # no episode ended: nothing reset
    np.testing.assert_array_equal(targets[2], targets[0])
    # the third step ended both episodes: the fresh state is the env's reset with the carried key
    fresh = jax.vmap(core.reset)(jax.vmap(jax.random.split)(reset_key)[:, 0])
    np.testing.assert_array_equal(targets[3], np.asarray(fresh.info["target_position"]))
    np.testing.assert_array_equal(np.asarray(state.obs), np.asarray(fresh.obs))
    np.testing.assert_array_equal(np.asarray(state.info["t"]), 0)
    assert not np.allclose(targets[3], targets[0])
