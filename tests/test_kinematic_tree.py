"""The kinematic-tree controller, against MuJoCo's C functions, numpy least squares
and finite differences (float64)."""

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest
from mujoco import mjx

import qpjax
from qpjax import constraints as C
from qpjax import tasks as T

OPTS = qpjax.SolverOptions(iterations=25, regularization=1e-9)


def c_state(m, qpos, qvel=None):
    d = mujoco.MjData(m)
    d.qpos[:] = qpos
    if qvel is not None:
        d.qvel[:] = qvel
    mujoco.mj_forward(m, d)
    return d


def c_site_jac(m, d, name):
    sid = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, name)
    jp, jr = np.zeros((3, m.nv)), np.zeros((3, m.nv))
    mujoco.mj_jacSite(m, d, jp, jr, sid)
    return np.vstack([jp, jr])


def c_mass(m, d):
    M = np.zeros((m.nv, m.nv))
    mujoco.mj_fullM(m, d, M)
    return M


def build(model, tasks, constraints=(), **kw):
    ctrl = qpjax.KinematicTreeController(model, dt=kw.pop("dt", 0.01), options=kw.pop("options", OPTS), **kw)
    for name, task, prio, w in tasks:
        ctrl.add_task(name, task, priority=prio, weight=w)
    for name, c in constraints:
        ctrl.add_constraint(name, c)
    c = ctrl.build()
    return c, jax.jit(c.solve)


@pytest.fixture(scope="module")
def panda():
    return qpjax.models.panda()


@pytest.fixture(scope="module")
def arm3():
    return qpjax.models.arm3()


@pytest.fixture(scope="module")
def velocity_only(panda):
    return build(panda, [("twist", T.BodyVelocityTask("tcp"), 0, 1.0)])


def test_body_velocity_task_reaches_target(panda, velocity_only):
    c, solve = velocity_only
    rng = np.random.default_rng(0)
    q = panda.key_qpos[0] + rng.normal(size=7) * 0.2
    target = rng.normal(size=6) * 0.3
    p = c.init_params()
    p["twist"] = p["twist"]._replace(target=target)
    cmd = solve(p, c.make_data(q))
    assert int(cmd.status) == qpjax.Status.SOLUTION_FOUND
    J = c_site_jac(panda, c_state(panda, q), "tcp")
    np.testing.assert_allclose(J @ np.asarray(cmd.joint_velocity), target, atol=1e-6)
    # selection: only the linear rows matter
    sel = np.array([1, 1, 1, 0, 0, 0.0])
    p["twist"] = p["twist"]._replace(selection=sel)
    v1 = np.asarray(solve(p, c.make_data(q)).joint_velocity)
    p["twist"] = p["twist"]._replace(target=target + np.array([0, 0, 0, 5.0, -3.0, 2.0]))
    v2 = np.asarray(solve(p, c.make_data(q)).joint_velocity)
    np.testing.assert_allclose(v1, v2, atol=1e-9)
    np.testing.assert_allclose(J[:3] @ v1, target[:3], atol=1e-6)


def test_reference_and_root_frames(panda):
    rng = np.random.default_rng(1)
    q = panda.key_qpos[0] + rng.normal(size=7) * 0.2
    target = rng.normal(size=6) * 0.3
    c, solve = build(panda, [("twist", T.BodyVelocityTask("tcp", root="link3", reference="link7"), 0, 1.0)])
    p = c.init_params()
    p["twist"] = p["twist"]._replace(target=target)
    v = np.asarray(solve(p, c.make_data(q)).joint_velocity)
    d = c_state(panda, q)
    # only joints between link3 and the tcp move (joint4..7)
    np.testing.assert_allclose(v[:3], 0.0, atol=1e-6)
    sid = mujoco.mj_name2id(panda, mujoco.mjtObj.mjOBJ_SITE, "tcp")
    jb, jr = [np.zeros((3, 7)) for _ in range(2)], [np.zeros((3, 7)) for _ in range(2)]
    mujoco.mj_jac(panda, d, jb[0], jb[1], d.site_xpos[sid], panda.site_bodyid[sid])
    mujoco.mj_jac(panda, d, jr[0], jr[1], d.site_xpos[sid], mujoco.mj_name2id(panda, mujoco.mjtObj.mjOBJ_BODY, "link3"))
    R = d.xmat[mujoco.mj_name2id(panda, mujoco.mjtObj.mjOBJ_BODY, "link7")].reshape(3, 3)
    twist_in_ref = np.concatenate([R.T @ (jb[0] - jr[0]) @ v, R.T @ (jb[1] - jr[1]) @ v])
    # 4 joints cannot make any 6-D twist: the least-squares one, as numpy has it
    J = np.vstack([R.T @ (jb[0] - jr[0]), R.T @ (jb[1] - jr[1])])[:, 3:]
    best = np.linalg.lstsq(J, target, rcond=None)[0]
    np.testing.assert_allclose(twist_in_ref, J @ best, atol=1e-5)


@pytest.mark.slow
def test_strict_hierarchy_and_weights_on_the_arm(panda):
    rng = np.random.default_rng(2)
    q = panda.key_qpos[0] + rng.normal(size=7) * 0.2
    twist = rng.normal(size=6) * 0.3
    vjoint = rng.normal(size=7)
    J = c_site_jac(panda, c_state(panda, q), "tcp")
    # two levels: the twist is kept exactly whatever the posture task wants
    c, solve = build(panda, [("twist", T.BodyVelocityTask("tcp"), 0, 1.0), ("joints", T.JointVelocityTask(), 1, 1.0)])
    p = c.init_params()
    p["twist"] = p["twist"]._replace(target=twist)
    for w in (1e-3, 1.0, 1e3):
        p["joints"] = p["joints"]._replace(target=vjoint, weight=w)
        v = np.asarray(solve(p, c.make_data(q)).joint_velocity)
        np.testing.assert_allclose(J @ v, twist, atol=1e-6)
        # and the posture is the best one in the null space of J
        N = np.eye(7) - np.linalg.pinv(J) @ J
        expected = np.linalg.pinv(J) @ twist + N @ vjoint
        np.testing.assert_allclose(v, expected, atol=1e-5)
    # one level: weighted trade-off
    c1, solve1 = build(panda, [("twist", T.BodyVelocityTask("tcp"), 0, 1.0), ("joints", T.JointVelocityTask(), 0, 1.0)])
    p1 = c1.init_params()
    p1["twist"] = p1["twist"]._replace(target=twist)
    for w in (0.1, 10.0):
        p1["joints"] = p1["joints"]._replace(target=vjoint, weight=w)
        v = np.asarray(solve1(p1, c1.make_data(q)).joint_velocity)
        expected = np.linalg.lstsq(
            np.vstack([J, np.sqrt(w) * np.eye(7)]), np.concatenate([twist, np.sqrt(w) * vjoint]), rcond=None
        )[0]
        np.testing.assert_allclose(v, expected, atol=1e-6)


@pytest.fixture(scope="module")
def closed_loop(panda):
    """Panda, pose at level 0, posture at level 1, joint position, velocity and force
    limits, force output with bias, simulated by mjx.step with dt = the physics step."""
    dt = float(panda.opt.timestep)
    c, _ = build(
        panda,
        [("reach", T.BodyPoseTask("tcp"), 0, 1.0), ("posture", T.JointPositionTask(), 1, 1.0)],
        [
            ("position", C.JointPositionConstraint()),
            ("velocity", C.JointVelocityConstraint()),
            ("force", C.JointForceConstraint()),
        ],
        dt=dt,
        velocity_output=True,
        force_output=True,
        include_bias_force_in_command=True,
        options=qpjax.SolverOptions(),
    )
    mm = c.mjx_model
    tcp = c.frame_index("tcp")

    def step(carry, _):
        d, p = carry
        cmd = c.solve(p, d)
        kin = c.kinematics(d)
        d = mjx.step(mm, d.replace(ctrl=cmd.joint_force))
        pos_err = jnp.linalg.norm(p["reach"].position_target - kin.pos[tcp])
        R_star = qpjax.rotation.quaternion_to_matrix(p["reach"].orientation_target)
        rot_err = jnp.linalg.norm(qpjax.rotation.log(R_star @ kin.rot[tcp].T))
        return (d, p), (pos_err, rot_err, d.qpos, d.qvel, cmd.status, cmd.joint_force)

    run = jax.jit(lambda d, p: jax.lax.scan(step, (d, p), None, length=600)[1])
    return c, run


@pytest.mark.slow
def test_closed_loop_pose_converges(panda, closed_loop):
    c, run = closed_loop
    p = c.init_params()
    d0 = c_state(panda, panda.key_qpos[0])
    tcp = mujoco.mj_name2id(panda, mujoco.mjtObj.mjOBJ_SITE, "tcp")
    p["reach"] = p["reach"]._replace(position_target=d0.site_xpos[tcp] + np.array([0.08, -0.05, 0.06]))
    quat = np.zeros(4)
    R0 = d0.site_xmat[tcp].reshape(3, 3)
    Rz = np.array([[np.cos(0.3), -np.sin(0.3), 0], [np.sin(0.3), np.cos(0.3), 0], [0, 0, 1]])
    mujoco.mju_mat2Quat(quat, (Rz @ R0).reshape(-1))
    p["reach"] = p["reach"]._replace(orientation_target=quat)
    p["posture"] = p["posture"]._replace(target=panda.key_qpos[0])
    p = jax.tree.map(jnp.asarray, p)  # same types as the other scenario: one compilation
    pos_err, rot_err, qpos, qvel, status, force = map(np.asarray, run(c.make_data(panda.key_qpos[0]), p))
    assert np.all(status == qpjax.Status.SOLUTION_FOUND)
    err = pos_err + rot_err
    moving = err > 1e-6
    assert np.all(np.diff(err)[moving[1:]] < 0), "pose error must decrease strictly"
    assert pos_err[-1] < 1e-3 and rot_err[-1] < 1e-2
    # limits: force commands within the actuator range (bias included)
    assert np.all(np.abs(force) <= np.array([87] * 4 + [12] * 3) + 1e-6)


@pytest.mark.slow
def test_closed_loop_limits_hold(panda, closed_loop):
    """An unreachable pose and a posture beyond the joint limits: every limit holds."""
    c, run = closed_loop
    p = c.init_params()
    p["reach"] = p["reach"]._replace(position_target=np.array([1.5, 0.8, 1.2]), position_gain=np.asarray(50.0))
    p["posture"] = p["posture"]._replace(target=panda.jnt_range[:, 1] + 1.0, gain=np.asarray(50.0))
    p = jax.tree.map(jnp.asarray, p)  # the same types as the pose scenario: no second compilation
    pos_err, rot_err, qpos, qvel, status, force = map(np.asarray, run(c.make_data(panda.key_qpos[0]), p))
    assert np.all(np.isfinite(qpos)) and np.all(status != qpjax.Status.NO_SOLUTION)
    vmax = np.array([2.175] * 4 + [2.61] * 3)
    assert np.all(qpos >= panda.jnt_range[:, 0] - 1e-4) and np.all(qpos <= panda.jnt_range[:, 1] + 1e-4)
    assert np.all(np.abs(qvel) <= vmax + 1e-4)
    assert np.max(np.abs(qvel)) > 0.9 * vmax.min()  # the velocity limit was active
    assert np.all(np.abs(force) <= np.array([87] * 4 + [12] * 3) + 1e-6)


@pytest.mark.slow
def test_force_output_from_velocity_and_velocity_from_force(arm3):
    rng = np.random.default_rng(3)
    q, qd = np.array([0.2, 0.5, 0.7]), rng.normal(size=3) * 0.3
    d = c_state(arm3, q, qd)
    M, b = c_mass(arm3, d), d.qfrc_bias.copy()
    dt = 0.01
    for bias in (True, False):
        c, solve = build(
            arm3,
            [("joints", T.JointVelocityTask(), 0, 1.0)],
            dt=dt,
            force_output=True,
            include_bias_force_in_command=bias,
        )
        p = c.init_params()
        p["joints"] = p["joints"]._replace(target=np.array([0.3, -0.2, 0.1]))
        cmd = solve(p, c.make_data(q, qd))
        v = np.asarray(cmd.joint_velocity)
        np.testing.assert_allclose(v, [0.3, -0.2, 0.1], atol=1e-7)
        np.testing.assert_allclose(cmd.joint_force, M @ (v - qd) / dt + (b if bias else 0), atol=1e-7)
    # only joint_force: the velocity output comes from the dynamics
    c, solve = build(
        arm3, [("torque", T.JointForceTask(), 0, 1.0)], dt=dt, force_output=True, include_bias_force_in_command=True
    )
    p = c.init_params()
    p["torque"] = p["torque"]._replace(target=np.array([1.0, -2.0, 0.5]))
    cmd = solve(p, c.make_data(q, qd))
    tau = np.array([1.0, -2.0, 0.5])
    np.testing.assert_allclose(cmd.joint_force, tau + b, atol=1e-6)
    np.testing.assert_allclose(cmd.joint_velocity, qd + dt * np.linalg.solve(M, tau), atol=1e-6)


def test_force_limits_include_bias(arm3):
    """Both variables: τ = M (v − q̇)/dt holds, and τ + b stays within the actuator range."""
    q, qd = np.array([0.0, 1.0, 0.5]), np.zeros(3)
    d = c_state(arm3, q, qd)
    M, b = c_mass(arm3, d), d.qfrc_bias.copy()
    dt = 0.01
    c, solve = build(
        arm3,
        [("joints", T.JointVelocityTask(), 0, 1.0)],
        [("force", C.JointForceConstraint())],
        dt=dt,
        force_output=True,
    )
    p = c.init_params()
    p["joints"] = p["joints"]._replace(target=np.array([5.0, 5.0, -5.0]))  # far too fast for the torques
    cmd = solve(p, c.make_data(q, qd))
    assert int(cmd.status) == qpjax.Status.SOLUTION_FOUND
    force = np.asarray(cmd.joint_force)
    limit = np.array([20.0, 20.0, 10.0])
    assert np.all(np.abs(force) <= limit + 1e-5)
    assert np.any(np.abs(force) > limit - 1e-3)  # saturated
    v = np.asarray(cmd.joint_velocity)
    np.testing.assert_allclose(force - b, M @ (v - qd) / dt, atol=1e-5)


def test_position_limit_holds_after_the_physics_substeps(arm3):
    """A torque held over a 10 ms control period and integrated by MuJoCo's 5
    Euler steps of 2 ms (C ``mj_step`` is the reference): with ``substeps=5`` the
    shoulder, driven at its limit while moving towards it at 1.5 rad/s, ends the
    period on the limit; with the one-step bound ``q + dt v`` it ends
    ``0.4 (q̇ − v) dt`` past it (about 2 mrad here)."""
    dt, n = 0.01, 5
    hi = arm3.jnt_range[1, 1]
    q, qd = np.array([0.3, hi - 0.01, 0.4]), np.array([0.0, 1.5, 0.0])
    ends = {}
    for substeps in (1, n):
        c, solve = build(
            arm3,
            [("joints", T.JointVelocityTask(), 0, 1.0)],
            [("position", C.JointPositionConstraint(substeps=substeps))],
            dt=dt,
            force_output=True,
            include_bias_force_in_command=True,
        )
        p = c.init_params()
        p["joints"] = p["joints"]._replace(target=np.array([0.0, 2.0, 0.0]))  # pushes the shoulder on
        cmd = solve(p, c.make_data(q, qd))
        assert int(cmd.status) == qpjax.Status.SOLUTION_FOUND
        v = float(cmd.joint_velocity[1])
        d = c_state(arm3, q, qd)
        d.ctrl[:] = np.asarray(cmd.joint_force) / arm3.actuator_gear[:, 0]
        for _ in range(n):
            mujoco.mj_step(arm3, d)
        ends[substeps] = (float(d.qpos[1]) - hi, v)
    past, v1 = ends[1]
    np.testing.assert_allclose(past, 0.4 * (qd[1] - v1) * dt, rtol=0.05)  # the one-step bound overshoots
    assert past > 1.5e-3
    past, v5 = ends[n]
    assert abs(past) < 2e-5  # on the limit: the bound is the physics' travel
    np.testing.assert_allclose(v5, (0.01 - 0.4 * qd[1] * dt) / (0.6 * dt), rtol=1e-6)
    with pytest.raises(qpjax.errors.ConfigurationError, match="substeps must be a positive integer"):
        C.JointPositionConstraint(substeps=0)


def test_braking_bound_stops_a_fast_joint_at_its_limit(arm3):
    """Closed loop in C MuJoCo (5 ``mj_step`` of 2 ms a 10 ms period, the
    controller's torque held): the shoulder, driven at 2 rad/s towards its limit
    1 rad away under its 20 N·m torque limit. With the one-period position
    bound alone it arrives too fast to stop: unsolved steps and a joint past its
    range. With the braking bound every step is solved, the joint never passes
    the limit (to the substeps' change of the mass matrix) and ends on it."""
    hi = arm3.jnt_range[1, 1]

    def closed_loop(braking):
        constraints = [
            ("position", C.JointPositionConstraint(substeps=5)),
            ("torque", C.JointForceConstraint()),
        ]
        if braking:
            constraints.append(("braking", C.JointBrakingConstraint(max_deceleration=10.0, substeps=5)))
        c, solve = build(
            arm3,
            [("joints", T.JointVelocityTask(), 0, 1.0)],
            constraints,
            dt=0.01,
            force_output=True,
            include_bias_force_in_command=True,
        )
        p = c.init_params()
        p["joints"] = p["joints"]._replace(target=np.array([0.0, 2.0, 0.0]))
        d = c_state(arm3, np.array([0.3, hi - 1.0, 0.4]))
        unsolved, past = 0, -np.inf
        for _ in range(120):
            cmd = solve(p, c.make_data(d.qpos.copy(), d.qvel.copy()))
            unsolved += int(cmd.status) != qpjax.Status.SOLUTION_FOUND
            d.ctrl[:] = np.asarray(cmd.joint_force) / arm3.actuator_gear[:, 0]
            for _ in range(5):
                mujoco.mj_step(arm3, d)
            past = max(past, float(d.qpos[1]) - hi)
        return unsolved, past, float(d.qpos[1]) - hi

    unsolved, past, _ = closed_loop(braking=False)
    assert unsolved >= 1 and past > 5e-3
    unsolved, past, end = closed_loop(braking=True)
    assert unsolved == 0
    assert past < 1e-6
    assert abs(end) < 1e-5
    with pytest.raises(qpjax.errors.ConfigurationError, match="max_deceleration must be > 0"):
        C.JointBrakingConstraint(max_deceleration=[1.0, 0.0, 1.0])


@pytest.mark.slow
def test_batched_equals_loop_and_gradient_matches_fd(arm3):
    c, solve = build(
        arm3,
        [("reach", T.BodyPositionTask("tip"), 0, 1.0), ("posture", T.JointPositionTask(), 1, 0.1)],
        [("velocity", C.JointVelocityConstraint())],
    )
    rng = np.random.default_rng(4)
    B = 64
    qs = rng.uniform(-1, 1, size=(B, 3))
    base = c.init_params()
    params = jax.tree.map(lambda a: jnp.broadcast_to(a, (B,) + a.shape), base)
    targets = np.array([0.3, 0.1, 0.4]) + rng.normal(size=(B, 3)) * 0.05
    params["reach"] = params["reach"]._replace(target=jnp.asarray(targets))
    datas = jax.vmap(lambda q: c.make_data(q))(jnp.asarray(qs))
    batched = jax.jit(jax.vmap(c.solve))(params, datas)
    for i in range(0, B, 9):
        p_i = jax.tree.map(lambda a: a[i], params)
        single = solve(p_i, c.make_data(qs[i]))
        np.testing.assert_allclose(batched.joint_velocity[i], single.joint_velocity, atol=1e-9)

    tip = c.frame_index("tip")
    goal = jnp.array([0.35, 0.05, 0.45])

    def tracking_error(gain_target):
        gain, target = gain_target
        p = dict(base)
        p["reach"] = p["reach"]._replace(gain=gain, target=target)
        d = c.make_data(qs[0])
        v = c.solve(p, d).joint_velocity
        kin = c.kinematics(d.replace(qpos=d.qpos + c.ctx.dt * v))
        return jnp.sum((kin.pos[tip] - goal) ** 2)

    x0 = (jnp.asarray(10.0), jnp.asarray(targets[0]))
    value_and_grad = jax.jit(jax.value_and_grad(tracking_error))  # one compile; FD reuses it
    g = value_and_grad(x0)[1]
    f = lambda x: value_and_grad(x)[0]
    eps = 1e-5
    fd_gain = (f((x0[0] + eps, x0[1])) - f((x0[0] - eps, x0[1]))) / (2 * eps)
    np.testing.assert_allclose(g[0], fd_gain, rtol=0.05)
    for k in range(3):
        e = np.zeros(3)
        e[k] = eps
        fd = (f((x0[0], x0[1] + e)) - f((x0[0], x0[1] - e))) / (2 * eps)
        np.testing.assert_allclose(g[1][k], fd, rtol=0.05, atol=1e-8)


def test_singular_unreachable_and_nan_targets_never_nan(arm3):
    c, solve = build(
        arm3,
        [("reach", T.BodyPoseTask("tip"), 0, 1.0), ("posture", T.JointPositionTask(), 1, 1.0)],
        [("velocity", C.JointVelocityConstraint()), ("position", C.JointPositionConstraint())],
    )
    p = c.init_params()
    stretched = np.zeros(3)  # shoulder and elbow aligned: a singular configuration
    p["reach"] = p["reach"]._replace(position_target=np.array([3.0, 2.0, 1.0]))  # out of reach
    cmd = solve(p, c.make_data(stretched))
    assert np.all(np.isfinite(cmd.joint_velocity))
    assert int(cmd.status) == qpjax.Status.SOLUTION_FOUND
    assert np.all(np.abs(cmd.joint_velocity) <= np.array([2.0, 2.0, 2.5]) + 1e-6)
    p["reach"] = p["reach"]._replace(position_target=np.array([np.nan, 0.0, 0.3]))
    cmd = solve(p, c.make_data(stretched))
    assert int(cmd.status) == qpjax.Status.NO_SOLUTION
    np.testing.assert_array_equal(cmd.joint_velocity, 0.0)  # the safe command
    # a state outside the joint range with a velocity limit too tight to return: infeasible
    p = c.init_params()
    p["velocity"] = p["velocity"]._replace(maximum=np.full(3, 0.01))
    cmd = solve(p, c.make_data(np.array([0.0, 2.5, 0.0])))
    assert int(cmd.status) == qpjax.Status.NO_SOLUTION
    np.testing.assert_array_equal(cmd.joint_velocity, 0.0)


def test_bad_input_is_rejected_early(arm3):
    ctrl = qpjax.KinematicTreeController(arm3, dt=0.01)
    with pytest.raises(qpjax.errors.ModelError, match="unknown body or site 'hand'.*bodies: .*link3"):
        ctrl.add_task("reach", T.BodyPoseTask("hand"))
    with pytest.raises(ValueError, match="not a controlled joint.*yaw, shoulder, elbow"):
        ctrl.add_task("j", T.JointPositionTask(joints=["knee"]))
    with pytest.raises(ValueError, match="weight must be finite and >= 0"):
        ctrl.add_task("reach", T.BodyPositionTask("tip"), weight=-1.0)
    for bad in (-1, 1.5, True):  # a level is an int >= 0
        with pytest.raises(qpjax.errors.ConfigurationError, match="priority must be an int >= 0"):
            ctrl.add_task("reach", T.BodyPositionTask("tip"), priority=bad)
    ctrl.add_task("reach", T.BodyPositionTask("tip"))
    with pytest.raises(ValueError, match="duplicate name 'reach'"):
        ctrl.add_constraint("reach", C.JointVelocityConstraint())
    with pytest.raises(ValueError, match="unknown hinge/slide joint"):
        qpjax.KinematicTreeController(arm3, dt=0.01, joints=["nope"])
    with pytest.raises(ValueError, match="dt must be"):
        qpjax.KinematicTreeController(arm3, dt=0.0)
    c = ctrl.build()
    p = c.init_params()
    with pytest.raises(qpjax.errors.ConfigurationError, match="no field 'position'; its fields: target, feedforward"):
        p["reach"]._replace(position=jnp.zeros(3))
    p["reach"] = p["reach"]._replace(target=jnp.zeros(6))
    with pytest.raises(qpjax.errors.ShapeError, match=r"params\['reach'\].target has shape \(6,\); expected \(3,\)"):
        c.solve(p, c.make_data())
    with pytest.raises(RuntimeError, match="built"):
        ctrl.add_task("more", T.JointVelocityTask())
    # joint_force is impossible without actuators
    bare = mujoco.MjModel.from_xml_string(
        "<mujoco><worldbody><body><joint name='j' axis='0 0 1'/><geom size='0.1'/></body></worldbody></mujoco>"
    )
    ctrl = qpjax.KinematicTreeController(bare, dt=0.01)
    with pytest.raises(ValueError, match="joint_force, which is impossible here: joints j have no actuator"):
        ctrl.add_task("f", T.JointForceTask())
