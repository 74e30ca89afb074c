"""The AUV controller: actuation matrices against MuJoCo's C actuator forces,
allocations against a float64 Clarabel reference, closed loops in MJX."""

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest
from mujoco import mjx

import qpjax
from qpjax import constraints as C
from qpjax import tasks as T
from qpjax.errors import ConfigurationError
from qpjax.testing.textbook import level_optimum, textbook_hierarchy


def random_pose(rng):
    q = rng.normal(size=4)
    return np.concatenate([rng.normal(size=3), q / np.linalg.norm(q)])


def c_actuation(m, qpos, actuators, body):
    """Columns [R_bᵀ f_world; τ_body] per unit ctrl, from MuJoCo's own qfrc_actuator
    (a free joint's generalized force: world force, body-frame torque about its origin)."""
    d = mujoco.MjData(m)
    d.qpos[:] = qpos
    mujoco.mj_forward(m, d)
    R = d.xmat[body].reshape(3, 3)
    dof = m.jnt_dofadr[m.body_jntadr[body]]
    cols = []
    for a in actuators:
        d.ctrl[:] = 0
        d.ctrl[a] = 1.0
        mujoco.mj_fwdActuation(m, d)
        qf = d.qfrc_actuator[dof : dof + 6]
        cols.append(np.concatenate([R.T @ qf[:3], qf[3:]]))
    return np.array(cols).T, d


def hand_actuation(m, d, sites, body):
    """[d_i; p_i × d_i] from the site frames (thrust along the site z-axis)."""
    R, p = d.xmat[body].reshape(3, 3), d.xpos[body]
    cols = []
    for s in sites:
        di = R.T @ d.site_xmat[s].reshape(3, 3)[:, 2]
        pi = R.T @ (d.site_xpos[s] - p)
        cols.append(np.concatenate([di, np.cross(pi, di)]))
    return np.array(cols).T


@pytest.fixture(scope="module")
def rov():
    m = qpjax.models.load("rov8")
    ctrl = qpjax.AUVController(m, vehicle="hull", dt=0.02)
    ctrl.add_task("wrench", T.VehicleForceTask("hull", reference="hull"), priority=0)
    ctrl.add_task("least", T.LeastThrustTask(), priority=1)
    ctrl.add_constraint("limits", C.ThrustLimitConstraint())
    c = ctrl.build()
    return m, c, jax.jit(c.solve), jax.jit(c.kinematics)


def test_actuation_matrix_rov(rov):
    m, c, _, kin = rov
    rng = np.random.default_rng(0)
    body = c.ctx.body
    for _ in range(4):
        qpos = random_pose(rng)
        B_c, d = c_actuation(m, qpos, c.ctx.actuators, body)
        B = np.asarray(kin(c.make_data(qpos)).B)
        np.testing.assert_allclose(B, hand_actuation(m, d, c.ctx.sites, body), atol=1e-9)
        np.testing.assert_allclose(B, B_c, atol=1e-9)


def test_actuation_matrix_moving_thrusters():
    m = qpjax.models.load("azimuth_auv")
    ctrl = qpjax.AUVController(m, vehicle="hull")
    ctrl.add_task("wrench", T.VehicleForceTask("hull", reference="hull"))
    c = ctrl.build()
    kin = jax.jit(c.kinematics)
    rng = np.random.default_rng(1)
    hinge = [
        m.jnt_qposadr[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, j)] for j in ("azimuth_left", "azimuth_right")
    ]
    seen = []
    for angles in ([0.0, 0.0], [0.7, -0.4], [-1.5, 2.0]):
        qpos = np.concatenate([random_pose(rng), np.zeros(2)])
        qpos[hinge] = angles
        B_c, d = c_actuation(m, qpos, c.ctx.actuators, c.ctx.body)
        B = np.asarray(kin(c.make_data(qpos)).B)
        np.testing.assert_allclose(B, hand_actuation(m, d, c.ctx.sites, c.ctx.body), atol=1e-9)
        np.testing.assert_allclose(B, B_c, atol=1e-9)
        # the pods' thrust axis follows the hinge: [cos a, sin a, 0] in the body frame
        np.testing.assert_allclose(B[:3, 0], [np.cos(angles[0]), np.sin(angles[0]), 0], atol=1e-9)
        seen.append(B)
    assert not np.allclose(seen[0], seen[1])


def test_feasible_wrench_and_least_thrust(rov):
    m, c, solve, kin = rov
    rng = np.random.default_rng(2)
    p = c.init_params()
    lo, hi = m.actuator_ctrlrange[:, 0], m.actuator_ctrlrange[:, 1]
    for _ in range(3):
        qpos = random_pose(rng)
        B = np.asarray(kin(c.make_data(qpos)).B, np.float64)
        F = B @ rng.uniform(0.3 * lo, 0.3 * hi)  # reachable
        p["wrench"] = p["wrench"]._replace(target=jnp.asarray(F))
        cmd = solve(p, c.make_data(qpos))
        assert int(cmd.status) == qpjax.Status.SOLUTION_FOUND
        f = np.asarray(cmd.thrust)
        np.testing.assert_allclose(B @ f, F, atol=1e-6)
        # least thrust: min ||f||^2 s.t. B f = F, limits (float64 Clarabel, quadprog, DAQP)
        box = qpjax.Inequality(np.vstack([np.eye(8), -np.eye(8)]), np.concatenate([hi, -lo]))
        ref = level_optimum([[qpjax.LeastSquares(np.eye(8), np.zeros(8))]], 0, [box], [qpjax.Equality(B, F)])
        assert ref.feasible
        np.testing.assert_allclose(f, ref.x, atol=1e-5)


@pytest.mark.slow
def test_saturation_priorities_underwater(rov):
    """Level 0 holds depth, roll and pitch; level 1 asks for a surge and yaw that
    saturate the thrusters: level 0 is kept exactly, level 1 gets what remains."""
    m = rov[0]
    ctrl = qpjax.AUVController(m, vehicle="hull", dt=0.02)
    ctrl.add_task("attitude", T.VehicleForceTask("hull", reference="hull"), priority=0)
    ctrl.add_task("motion", T.VehicleForceTask("hull", reference="hull"), priority=1)
    ctrl.add_task("least", T.LeastThrustTask(), priority=2, weight=1e-3)
    ctrl.add_constraint("limits", C.ThrustLimitConstraint())
    c = ctrl.build()
    p = c.init_params()
    F0 = np.array([0, 0, -60.0, 4.0, -3.0, 0])  # heave, roll, pitch
    F1 = np.array([400.0, 0, 0, 0, 0, 60.0])  # surge and yaw, beyond the thrusters
    p["attitude"] = p["attitude"]._replace(target=jnp.asarray(F0), selection=jnp.array([0, 0, 1, 1, 1, 0.0]))
    p["motion"] = p["motion"]._replace(target=jnp.asarray(F1), selection=jnp.array([1, 0, 0, 0, 0, 1.0]))
    qpos = np.array([0, 0, -2.0, 1, 0, 0, 0])
    cmd = jax.jit(c.solve)(p, c.make_data(qpos))
    assert int(cmd.status) == qpjax.Status.SOLUTION_FOUND
    f = np.asarray(cmd.thrust)
    with pytest.warns(DeprecationWarning, match="now AUVCommand.thrust"):
        np.testing.assert_array_equal(np.asarray(cmd.joint_force), f)  # the old name, deprecated
    B = np.asarray(c.kinematics(c.make_data(qpos)).B, np.float64)
    lo, hi = m.actuator_ctrlrange[:, 0], m.actuator_ctrlrange[:, 1]
    assert np.all(f <= hi + 1e-6) and np.all(f >= lo - 1e-6)
    np.testing.assert_allclose((B @ f)[[2, 3, 4]], F0[[2, 3, 4]], atol=1e-5)  # level 0 exact
    assert np.any(np.abs(f - hi) < 1e-3) or np.any(np.abs(f - lo) < 1e-3)  # saturated
    # the whole hierarchy against the float64 reference
    S0, S1 = np.diag([0, 0, 1, 1, 1, 0.0]), np.diag([1, 0, 0, 0, 0, 1.0])
    levels = [
        [qpjax.LeastSquares(S0 @ B, S0 @ F0)],
        [qpjax.LeastSquares(S1 @ B, S1 @ F1)],
        [qpjax.LeastSquares(np.eye(8), np.zeros(8), 1e-3)],
    ]
    box = qpjax.Inequality(np.vstack([np.eye(8), -np.eye(8)]), np.concatenate([hi, -lo]))
    ref = textbook_hierarchy(levels, [box])
    assert all(o.feasible for o in ref)
    np.testing.assert_allclose(
        qpjax.level_costs(levels, f)[:2], qpjax.level_costs(levels, ref[-1].x)[:2], rtol=1e-4, atol=1e-4
    )
    # unreachable: a NaN wrench target gives the safe command, not NaN
    p["motion"] = p["motion"]._replace(target=jnp.full(6, jnp.nan))
    bad = jax.jit(c.solve)(p, c.make_data(qpos))
    assert int(bad.status) == qpjax.Status.PARTIAL_SOLUTION_FOUND and np.all(np.isfinite(bad.thrust))


@pytest.mark.slow
def test_random_rov_allocations_are_solved_and_optimal():
    """The ROV allocation of ``qpjax.scenarios`` (depth, roll and pitch > body
    velocity, thrust limits, float32) on 256 random states: every one solved,
    every level at the float64 textbook optimum given the level above. Level 0
    meets its wrench exactly (cost 0 in N²) with 5 of 8 thrust directions free
    inside their limits; the certificate once held 8 of these 256 back
    (``NO_SOLUTION``) for the rounding of the gradient across the box."""
    from qpjax import scenarios

    _, c = scenarios.rov_controller()
    B = 256
    params, data = scenarios.rov_inputs(c, B)
    hier = jax.jit(jax.vmap(c.hierarchy))(params, data)
    cmd = jax.jit(jax.vmap(c.solve))(params, data)
    assert np.all(np.asarray(cmd.status) == qpjax.Status.SOLUTION_FOUND), np.unique(cmd.status, return_counts=True)
    for i in range(B):
        h = jax.tree.map(lambda a: np.asarray(a[i], np.float64), hier)
        levels = [[qpjax.LeastSquares(t.A, t.b, t.weight) for t in lv] for lv in h.levels]
        ineq = [qpjax.Inequality(t.G, t.h) for t in h.inequalities]
        ref = textbook_hierarchy(levels, ineq)
        assert all(o.feasible for o in ref), i
        got = qpjax.level_costs(levels, np.asarray(cmd.thrust[i], np.float64))
        for k, o in enumerate(ref):
            assert got[k] - o.cost <= 1e-3 * (1.0 + abs(o.cost)), (i, k, got[k], o.cost)


def _rollout(c, params, data, steps, substeps):
    mm = c.mjx_model

    def control(d, _):
        cmd = c.solve(params, d)
        d = c.apply(d, cmd)
        for _ in range(substeps):
            d = mjx.step(mm, d)
        return d, (d.qpos, d.qvel, cmd.status, cmd.thrust)

    return jax.jit(lambda d: jax.lax.scan(control, d, None, length=steps)[1])(data)


@pytest.mark.slow
def test_station_keeping_in_a_current():
    m = qpjax.models.load("rov8")
    m.opt.wind[:] = [0.3, -0.2, 0.0]  # 0.36 m/s current
    ctrl = qpjax.AUVController(m, vehicle="hull", dt=0.02)
    ctrl.add_task("station", T.VehiclePoseTask("hull"), priority=0)
    ctrl.add_task("least", T.LeastThrustTask(), priority=1, weight=1e-3)
    ctrl.add_constraint("limits", C.ThrustLimitConstraint())
    ctrl.add_constraint("rate", C.ThrustRateConstraint(max_rate=400.0))
    c = ctrl.build()
    p = c.init_params()
    kp, kd = np.asarray(p["station"].stiffness), np.asarray(p["station"].damping)
    p["station"] = p["station"]._replace(stiffness=jnp.asarray(kp * 16.0), damping=jnp.asarray(kd * 4.0))  # ω = 8
    steps = 1000  # 20 s
    qpos, qvel, status, f = map(np.asarray, _rollout(c, p, c.make_data(), steps, 2))
    assert np.all(status == qpjax.Status.SOLUTION_FOUND)
    err = np.linalg.norm(qpos[:, :3], axis=1)
    # a PD without integral action: buoyancy (+2.3 N) and drag leave an offset of a few cm
    assert np.max(err[250:]) < 0.05  # from 5 s to 20 s, within 5 cm of the station, in the current
    lo, hi = m.actuator_ctrlrange[:, 0], m.actuator_ctrlrange[:, 1]
    assert np.all(f <= hi + 1e-5) and np.all(f >= lo - 1e-5)
    assert np.max(np.abs(np.diff(f, axis=0))) <= 0.02 * 400.0 + 1e-4  # rate limit


@pytest.mark.slow
def test_moving_thrusters_reach_surge_and_yaw_rate():
    m = qpjax.models.load("azimuth_auv")
    thrusters = ["pod_left", "pod_right", "tunnel", "vertical_bow", "vertical_stern"]
    ctrl = qpjax.AUVController(m, vehicle="hull", thrusters=thrusters, dt=0.02)
    ctrl.add_task(
        "depth", T.VehiclePoseTask("hull", reference="hull"), priority=0
    )  # heave and pitch rows in the body frame
    ctrl.add_task("motion", T.VehicleVelocityTask("hull", reference="hull"), priority=1)
    ctrl.add_task("least", T.LeastThrustTask(), priority=2, weight=1e-3)
    ctrl.add_constraint("limits", C.ThrustLimitConstraint())
    c = ctrl.build()
    p = c.init_params()
    p["depth"] = p["depth"]._replace(selection=jnp.array([0, 0, 1, 0, 1, 0.0]))  # depth and pitch
    # surge drag fed forward, ½ ρ A |v| v: the inertia boxes of hull (0.19 x 0.19 m), pods and buoyancy
    # body give A ≈ 0.072 m², so D₂ ≈ 36
    # a P velocity loop: a stiff gain keeps the steady error of the unmodelled drag small
    p["motion"] = p["motion"]._replace(
        target=jnp.array([0.5, 0, 0, 0, 0, 0.2]),
        damping=jnp.full(6, 60.0),
        quadratic_drag=jnp.array([36.0, 0, 0, 0, 0, 0]),
        selection=jnp.array([1, 0, 0, 0, 0, 1.0]),
    )
    d = c.make_data()
    azimuth = [mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_ACTUATOR, a) for a in ("azimuth_left", "azimuth_right")]
    d = d.replace(ctrl=d.ctrl.at[np.asarray(azimuth)].set(jnp.array([0.3, -0.3])))  # pods toed in
    qpos, qvel, status, f = map(np.asarray, _rollout(c, p, d, 750, 2))  # 15 s
    assert np.all(status != qpjax.Status.NO_SOLUTION)
    # body-frame surge and yaw rate at the end
    R_last = np.zeros(9)
    mujoco.mju_quat2Mat(R_last, qpos[-1, 3:7])
    surge = (R_last.reshape(3, 3).T @ qvel[-1, :3])[0]
    yaw_rate = qvel[-1, 5]
    assert abs(surge - 0.5) < 0.05 and abs(yaw_rate - 0.2) < 0.03
    assert abs(qpos[-1, 2]) < 0.05  # depth held


def test_bad_vehicle_input():
    rov = qpjax.models.load("rov8")
    with pytest.raises(ValueError, match="unknown vehicle body 'sub'.*hull"):
        qpjax.AUVController(rov, vehicle="sub")
    with pytest.raises(ValueError, match="must have a free joint"):
        qpjax.AUVController(rov, vehicle="buoyancy")
    with pytest.raises(ValueError, match="unknown thruster 't9'.*t1"):
        qpjax.AUVController(rov, vehicle="hull", thrusters=["t1", "t9"])
    az = qpjax.models.load("azimuth_auv")
    with pytest.raises(ValueError, match="'azimuth_left' is not a site actuator"):
        qpjax.AUVController(az, vehicle="hull", thrusters=["pod_left", "azimuth_left"])
    zero = qpjax.models.load("rov8")
    zero.actuator_gear[0, :3] = 0
    with pytest.raises(ValueError, match="'t1' has a zero thrust axis"):
        qpjax.AUVController(zero, vehicle="hull")
    ctrl = qpjax.AUVController(rov, vehicle="hull")
    with pytest.raises(ValueError, match="needs variable 'joint_velocity'"):
        ctrl.add_task("posture", T.JointPositionTask())
    with pytest.raises(ValueError, match="must target the vehicle body 'hull'"):
        ctrl.add_task("w", T.VehicleForceTask("buoyancy"))
    # an arm's body task is not silently rewritten: refused, its vehicle counterpart named
    with pytest.raises(ConfigurationError, match=r"BodyPoseTask is a kinematic-tree task.*VehiclePoseTask\('hull'"):
        ctrl.add_task("pose", T.BodyPoseTask("hull", position_priority=0, orientation_priority=1))
    with pytest.raises(ConfigurationError, match=r"VehicleVelocityTask\('hull', reference='hull'\)"):
        ctrl.add_task("motion", T.BodyVelocityTask("hull", reference="hull"))
