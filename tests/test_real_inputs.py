"""Models and states as users find them: a continuous joint, position servos, the
implicit integrator and a mesh (``servo_arm``), saturated levels, float32
gradients at active bounds. References: MuJoCo's C functions, the float64
textbook hierarchy of ``qpjax/testing/textbook.py``, float64 gradients checked by central
finite differences."""

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest

import qpjax
from qpjax import constraints as C
from qpjax import models
from qpjax import tasks as T
from qpjax.testing.fuzz import judge

F32 = jnp.float32


def _c_jac(m, q, site):
    d = mujoco.MjData(m)
    d.qpos[:] = q
    mujoco.mj_forward(m, d)
    sid = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, site)
    jp, jr = np.zeros((3, m.nv)), np.zeros((3, m.nv))
    mujoco.mj_jacSite(m, d, jp, jr, sid)
    return np.vstack([jp, jr]), d.site_xpos[sid].copy()


def _check_against_reference(H, sol, tol, i):
    """The solved levels of problem ``i`` against the textbook float64 reference,
    each given the solution qpjax handed it (``qpjax.testing.fuzz.judge``: cost
    within ``tol``, no row violated)."""
    hi = jax.tree.map(lambda a: np.asarray(a[i]), H)
    dtype = np.asarray(hi.levels[0][0].A).dtype.type
    fails = judge(
        hi.levels,
        hi.inequalities,
        hi.equalities,
        dtype,
        np.asarray(sol.x[i]),
        int(sol.num_levels_solved[i]),
        np.asarray(sol.level_x[i]),
        cost_tol=tol,
        violation_tol=1e-3,
    )
    assert not fails, f"problem {i}: {fails}"


# --- servo_arm: the model as users find it -----------------------------------------------------------


@pytest.fixture(scope="module")
def servo():
    return models.servo_arm()


def test_servo_arm_builds_and_its_kinematics_match_c_mujoco(servo):
    assert servo.opt.integrator == mujoco.mjtIntegrator.mjINT_IMPLICIT
    assert not servo.jnt_limited[0] and servo.ngeom > 0 and servo.nmesh == 1
    ctrl = qpjax.KinematicTreeController(servo, dt=0.01)
    ctrl.add_task("reach", T.BodyPositionTask("tip"))
    c = ctrl.build()  # mjx.put_model of the model as it is raises NotImplementedError (implicit)
    q = np.array([7.0, 0.3, -1.1, 2.0])  # the continuous joint past 2π
    kin = jax.jit(c.kinematics)(c.make_data(q))
    J, p = _c_jac(servo, q, "tip")
    k = list(c.ctx.frames).index("tip")
    np.testing.assert_allclose(np.asarray(kin.jac[k]), J, atol=1e-9)
    np.testing.assert_allclose(np.asarray(kin.pos[k]), p, atol=1e-9)


def test_default_limits_follow_the_actuators_as_c_mujoco_applies_them(servo):
    """Force limits: C MuJoCo's qfrc_actuator at saturating commands. A servo with
    a forcerange saturates at gear × forcerange; one without pushes with
    kp × error, limited by no force range (its ctrlrange is an angle); the
    Panda's motors give gear × ctrlrange."""
    ctrl = qpjax.KinematicTreeController(servo, dt=0.01)
    ctrl.add_task("reach", T.BodyPositionTask("tip"))
    ctrl.add_constraint("range", C.JointPositionConstraint())
    ctrl.add_constraint("torque", C.JointForceConstraint())
    p = ctrl.build().init_params(jnp.float64)
    np.testing.assert_array_equal(np.asarray(p["range"].lower)[0], -np.inf)
    np.testing.assert_array_equal(np.asarray(p["range"].upper)[0], np.inf)
    np.testing.assert_allclose(np.asarray(p["range"].upper)[1:], servo.jnt_range[1:, 1])
    d = mujoco.MjData(servo)
    upper = np.asarray(p["torque"].upper)
    for err in (10.0, 100.0):
        d.qpos[:] = 0.0
        d.ctrl[:] = err  # far beyond every joint: each servo pushes as hard as it may
        mujoco.mj_forward(servo, d)
        finite = np.isfinite(upper)
        np.testing.assert_allclose(d.qfrc_actuator[finite], upper[finite], rtol=1e-12)
        # no force range: kp × (command − position), with the command clipped to the
        # ctrlrange (an angle): far beyond the ctrlrange read as a force
        kp_err = 80.0 * np.minimum(err, servo.actuator_ctrlrange[~finite, 1])
        np.testing.assert_allclose(d.qfrc_actuator[~finite], kp_err, rtol=1e-12)
        assert np.all(d.qfrc_actuator[~finite] > 10 * servo.actuator_ctrlrange[~finite, 1])
    panda = models.panda()
    ctrl = qpjax.KinematicTreeController(panda, dt=0.01)
    ctrl.add_task("reach", T.BodyPositionTask("tcp"))
    ctrl.add_constraint("torque", C.JointForceConstraint())
    upper = np.asarray(ctrl.build().init_params(jnp.float64)["torque"].upper)
    d = mujoco.MjData(panda)
    d.ctrl[:] = panda.actuator_ctrlrange[:, 1]
    mujoco.mj_forward(panda, d)
    np.testing.assert_allclose(upper, d.qfrc_actuator, rtol=1e-12)


@pytest.fixture(scope="module")
def servo_controller(servo):
    ctrl = qpjax.KinematicTreeController(servo, dt=0.01)
    ctrl.add_task("reach", T.BodyPositionTask("tip"), priority=0)
    ctrl.add_task("posture", T.JointPositionTask(), priority=1, weight=0.1)
    ctrl.add_constraint("range", C.JointPositionConstraint())
    ctrl.add_constraint("velocity", C.JointVelocityConstraint(max_velocity=2.0))
    c = ctrl.build()
    solve = jax.jit(jax.vmap(lambda p, d: qpjax.solve_hierarchy(*c.hierarchy(p, d), options=c.options)))
    hierarchy = jax.jit(jax.vmap(c.hierarchy))
    return c, solve, hierarchy


def _servo_states(servo, B, seed):
    rng = np.random.default_rng(seed)
    lo = np.where(servo.jnt_limited, servo.jnt_range[:, 0], -8.0)
    hi = np.where(servo.jnt_limited, servo.jnt_range[:, 1], 8.0)
    q = rng.uniform(lo, hi, size=(B, servo.nq))
    targets = np.stack([_c_jac(servo, rng.uniform(lo, hi), "tip")[1] for _ in range(B)])
    return q, targets


@pytest.mark.slow
def test_continuous_joint_no_false_solution(servo, servo_controller):
    """The continuous joint contributes no position row (its bounds are ±inf); the
    float32 answers agree with the float64 reference. The same states with the
    old stand-in of ±1e6 bounds may be solved or not, but a wrong answer is never
    called solved (the status is judged row by row)."""
    c, solve, hierarchy = servo_controller
    B = 48
    q, targets = _servo_states(servo, B, seed=3)
    p = jax.tree.map(lambda a: jnp.broadcast_to(a, (B,) + a.shape), c.init_params(F32))
    p["reach"] = p["reach"]._replace(target=jnp.asarray(targets, F32), gain=jnp.full((B,), 20.0, F32))
    data = jax.vmap(c.make_data)(jnp.asarray(q, F32))
    H = hierarchy(p, data)
    sol = solve(p, data)
    assert np.all(np.asarray(sol.status) == qpjax.Status.SOLUTION_FOUND)
    for i in range(B):
        _check_against_reference(H, sol, 1e-3, i)
    big = p["range"]._replace(lower=p["range"].lower.at[:, 0].set(-1e6), upper=p["range"].upper.at[:, 0].set(1e6))
    p_big = dict(p, range=big)
    H_big, sol_big = hierarchy(p_big, data), solve(p_big, data)
    assert np.all(np.isfinite(np.asarray(sol_big.x)))
    for i in range(B):
        _check_against_reference(H_big, sol_big, 1e-3, i)


@pytest.mark.slow
def test_servo_arm_closed_loop_reaches_targets(servo, servo_controller):
    """The default-limit controller drives the servo arm's tip to reachable targets
    (the continuous joint winding past ±π where that is shorter), integrating the
    velocity command."""
    c, _, _ = servo_controller
    B = 16
    q0, targets = _servo_states(servo, B, seed=5)
    p = jax.tree.map(lambda a: jnp.broadcast_to(a, (B,) + a.shape), c.init_params(F32))
    p["reach"] = p["reach"]._replace(target=jnp.asarray(targets, F32), gain=jnp.full((B,), 10.0, F32))
    p["posture"] = p["posture"]._replace(target=jnp.asarray(q0, F32))

    def step(q, _):
        cmd = jax.vmap(c.solve)(p, jax.vmap(c.make_data)(q))
        return q + 0.01 * cmd.joint_velocity, cmd.status

    q, status = jax.jit(lambda q: jax.lax.scan(step, q, None, length=300))(jnp.asarray(q0, F32))
    tips = np.stack([_c_jac(servo, np.asarray(qi, np.float64), "tip")[1] for qi in q])
    err = np.linalg.norm(tips - targets, axis=1)
    assert np.mean(np.asarray(status) == qpjax.Status.SOLUTION_FOUND) > 0.99
    assert np.mean(err < 5e-3) >= 0.9, err


# --- saturated levels ------------------------------------------------------------------------------


def _panda_3level(iterations=20):
    panda = models.panda()
    ctrl = qpjax.KinematicTreeController(panda, dt=0.01, options=qpjax.SolverOptions(iterations=iterations))
    ctrl.add_task("reach", T.BodyPoseTask("tcp"), priority=0)
    ctrl.add_task("height", T.BodyPositionTask("link4"), priority=1)
    ctrl.add_task("posture", T.JointPositionTask(), priority=2, weight=0.1)
    ctrl.add_constraint("position", C.JointPositionConstraint())
    ctrl.add_constraint("velocity", C.JointVelocityConstraint())
    return panda, ctrl.build()


@pytest.fixture(scope="module")
def panda3():
    panda, c = _panda_3level()
    return panda, c


def _panda_inputs(panda, c, B, dtype, seed=1, spread=None):
    rng = np.random.default_rng(seed)
    lo, hi = panda.jnt_range[:, 0], panda.jnt_range[:, 1]
    q = (
        rng.uniform(lo, hi, size=(B, panda.nq))
        if spread is None
        else np.clip(panda.key_qpos[0] + rng.uniform(-spread, spread, size=(B, panda.nq)), lo + 0.05, hi - 0.05)
    )
    pos = np.stack([_c_jac(panda, rng.uniform(lo, hi), "tcp")[1] for _ in range(B)])
    p = jax.tree.map(lambda a: jnp.broadcast_to(a, (B,) + a.shape), c.init_params(dtype))
    p["reach"] = p["reach"]._replace(position_target=jnp.asarray(pos, dtype), position_gain=jnp.full((B,), 10.0, dtype))
    p["height"] = p["height"]._replace(
        target=jnp.broadcast_to(jnp.asarray([0, 0, 0.6], dtype), (B, 3)),
        selection=jnp.broadcast_to(jnp.asarray([0, 0, 1.0], dtype), (B, 3)),
    )
    return p, jax.vmap(c.make_data)(jnp.asarray(q, dtype))


@pytest.mark.slow
def test_saturated_levels_keep_the_levels_below_solvable(panda3):
    """Targets out of reach with gain 10: level 0 sits on velocity limits (4–7 of
    7 joints). The strongly active rows are frozen for the levels below, so they
    keep a feasible set with an interior: float32 solves them and matches the
    float64 reference, and level 0's task value is kept to 1e-5."""
    panda, c = panda3
    B = 48
    p, data = _panda_inputs(panda, c, B, F32)
    H = jax.jit(jax.vmap(c.hierarchy))(p, data)
    sol = jax.jit(jax.vmap(lambda h: qpjax.solve_hierarchy(*h, options=c.options)))(H)
    level_solved = np.asarray(sol.level_solved)
    assert level_solved[:, 0].all()
    assert level_solved[:, 1:].mean() >= 0.95, level_solved.mean(0)
    A0 = np.concatenate([np.asarray(t.A) for t in H.levels[0]], axis=1)
    lx = np.asarray(sol.level_x)
    change = np.abs(np.einsum("bij,bj->bi", A0, lx[:, -1] - lx[:, 0]))
    assert change.max() <= 1e-5 * (1 + np.abs(np.einsum("bij,bj->bi", A0, lx[:, 0])).max())
    saturated = 0
    for i in range(B):
        _check_against_reference(H, sol, 1e-3, i)
        v = lx[i, 0]
        saturated += np.sum(np.abs(np.abs(v) - np.asarray(p["velocity"].maximum[i])) < 1e-4) >= 4
    assert saturated >= B // 2  # the case this test is about


# --- float32 gradients at active bounds ------------------------------------------------------------


@pytest.mark.slow
def test_float32_gradients_at_active_bounds_match_float64(panda3):
    """jax.grad of joint_velocity² w.r.t. the pose task's position gain, per
    robot, on configurations over the whole joint range (several joints on
    their velocity limits): float32 within 5 % of float64 (which matches
    central finite differences), finite, and never orders of magnitude off.
    Two more robots of the batch have a NaN target and a zero quaternion: their
    command is the fallback and their gradient is finite and zero, so a batch
    gradient over them stays finite."""
    panda, c = panda3
    B = 32

    def loss(gain, p, d):
        p = dict(p, reach=p["reach"]._replace(position_gain=gain))
        return jnp.sum(c.solve(p, d).joint_velocity ** 2)

    def with_bad(p):
        reach = p["reach"]
        reach = reach._replace(
            position_target=reach.position_target.at[B].set(jnp.nan),
            orientation_target=reach.orientation_target.at[B + 1].set(0.0),
        )
        return dict(p, reach=reach)

    value_and_grad = jax.jit(jax.vmap(jax.value_and_grad(loss)))  # one compile a dtype; FD reuses it
    g = {}
    for dtype in (jnp.float64, F32):
        p, d = _panda_inputs(panda, c, B + 2, dtype, seed=7)
        p = with_bad(p)
        g_all = np.asarray(value_and_grad(p["reach"].position_gain, p, d)[1], np.float64)
        assert np.all(g_all[B:] == 0.0), g_all[B:]
        g[dtype] = g_all[:B]
    p, d = _panda_inputs(panda, c, B + 2, jnp.float64, seed=7)
    p = with_bad(p)
    gain, eps = p["reach"].position_gain, 1e-5
    value = lambda gain: np.asarray(value_and_grad(gain, p, d)[0])[:B]
    fd = (value(gain + eps) - value(gain - eps)) / (2 * eps)
    scale = 1e-3 * (1 + np.abs(fd).max())
    np.testing.assert_allclose(g[jnp.float64], fd, rtol=0.05, atol=scale)
    g32, g64 = g[F32], g[jnp.float64]
    assert np.all(np.isfinite(g32))
    within = np.abs(g32 - g64) <= 0.05 * np.abs(g64) + scale
    assert within.mean() >= 0.99, (g32[~within], g64[~within])
    assert np.all(np.abs(g32) <= 1e3 * (np.abs(g64) + scale))
