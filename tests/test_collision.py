"""Collision avoidance against C MuJoCo: signed distances, witness points and
normals against ``mj_geomDistance`` for every supported shape pair; each row
against central differences of ``mj_geomDistance`` along random joint
velocities; a closed loop on the shipped scene whose distances, from
``mj_geomDistance``, never fall below the minimum."""

import copy
import functools

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest

import qpjax
from qpjax import distance, models
from qpjax.constraints import CollisionAvoidanceConstraint
from qpjax.context import State
from qpjax.errors import ConfigurationError, ModelError
from qpjax.scenarios import ARM3_SCENE_PAIRS, arm3_scene_controller

# eight bodies, each on three slides and three hinges (chain kinematics), with one
# geom of every kind at an offset in its body, and a tilted plane in the world
_SHAPES = """<mujoco><asset><mesh name="tet" vertex="0 0 0  0.2 0 0  0 0.15 0  0 0 0.1  0.1 0.1 0.1"/></asset>
<worldbody><geom name="floor" type="plane" size="1 1 0.1" pos="0 0 -0.45" euler="0.1 -0.05 0"/>
{bodies}</worldbody></mujoco>"""
_GEOMS = [
    ("sph", 'type="sphere" size="0.07"'),
    ("cap", 'type="capsule" size="0.05 0.12"'),
    ("box", 'type="box" size="0.1 0.06 0.12"'),
    ("ell", 'type="ellipsoid" size="0.1 0.06 0.08"'),
    ("cyl", 'type="cylinder" size="0.06 0.1"'),
    ("mesh", 'type="mesh" mesh="tet"'),
    ("sph2", 'type="sphere" size="0.04"'),
    ("cap2", 'type="capsule" size="0.03 0.09"'),
]


def _shapes_model() -> mujoco.MjModel:
    bodies = ""
    for name, attrs in _GEOMS:
        axes = ("1 0 0", "0 1 0", "0 0 1")
        joints = "".join(
            f'<joint name="{name}_{kind}{i}" type="{kind}" axis="{axes[i]}"/>'
            for kind in ("slide", "hinge")
            for i in range(3)
        )
        geom = f'<geom name="{name}" {attrs} pos="0.02 -0.01 0.03" euler="0.3 0.2 0.1"/>'
        bodies += f'<body name="{name}_body">{joints}{geom}</body>'
    return mujoco.MjModel.from_xml_string(_SHAPES.format(bodies=bodies))


def _reference(model, q, pairs):
    """``(d, from, to)`` of ``mj_geomDistance`` for each pair at ``q``."""
    data = mujoco.MjData(model)
    data.qpos[:] = q
    mujoco.mj_kinematics(model, data)
    out = []
    for g1, g2 in pairs:
        ft = np.zeros(6)
        d = mujoco.mj_geomDistance(model, data, g1, g2, 10.0, ft)
        out.append((d, ft[:3].copy(), ft[3:].copy()))
    return out


def _row_models(model, col):
    """Per row of ``col``, the model in which ``mj_geomDistance`` of the row's
    geom pair is the row's distance: a capsule's sample becomes a sphere of its
    radius at that point of its segment (the whole geom: ``model`` itself)."""
    out = {}
    for (g1, g2), (f1, f2) in zip(col.geom_ids, col.row_parts):
        if (g1, g2, f1, f2) in out:
            continue
        m = model
        if f1 is not None or f2 is not None:
            m = copy.deepcopy(model)
            for g, f in ((g1, f1), (g2, f2)):
                if f is not None:
                    R = np.zeros(9)
                    mujoco.mju_quat2Mat(R, m.geom_quat[g])
                    m.geom_pos[g] = m.geom_pos[g] + R.reshape(3, 3) @ np.array([0.0, 0.0, f * m.geom_size[g, 1]])
                    m.geom_type[g] = mujoco.mjtGeom.mjGEOM_SPHERE
                    m.geom_rbound[g] = m.geom_size[g, 0]
                    m.geom_sameframe[g] = 0  # else mj_kinematics places it at the body's inertial frame
        out[(g1, g2, f1, f2)] = m
    return [out[(g1, g2, f1, f2)] for (g1, g2), (f1, f2) in zip(col.geom_ids, col.row_parts)]


def _row_reference(models, q, col):
    """``(d, from, to)`` of every row of ``col`` at ``q`` (:func:`_row_models`)."""
    return [_reference(m, q, [pair])[0] for m, pair in zip(models, col.geom_ids)]


@functools.cache
def _shapes_controller():
    model = _shapes_model()
    names = [n for n, _ in _GEOMS]
    ctrl = qpjax.KinematicTreeController(model, dt=0.01)
    ctrl.add_task("posture", qpjax.tasks.JointPositionTask())
    ctrl.add_constraint("collision", CollisionAvoidanceConstraint([(names + ["floor"], names)], detection_distance=5.0))
    c = ctrl.build()
    return model, c, c.spec.constraints["collision"]


@pytest.mark.slow
@pytest.mark.parametrize("dtype", [jnp.float32, jnp.float64])
def test_distances_match_mj_geomDistance(dtype):
    model, c, col = _shapes_controller()
    assert len(set(col.geom_ids)) == 36  # 28 pairs of the eight bodies' geoms, 8 with the plane
    assert len(col.geom_ids) == 36 + 2 * 8 * 5  # and 5 spheres along each capsule in each of its 8 pairs
    rng = np.random.default_rng(3)
    n = 48
    qs = np.concatenate(
        [np.hstack([rng.uniform(-0.35, 0.35, (n, 3)), rng.uniform(-np.pi, np.pi, (n, 3))]) for _ in _GEOMS], axis=1
    )
    dist = jax.jit(jax.vmap(lambda q: col.distances(State(c.kinematics(c.make_data(q)), 0.01))))(jnp.asarray(qs, dtype))
    dist = jax.tree.map(np.asarray, dist)
    assert all(a.dtype == dtype for a in jax.tree.leaves(dist))
    f64 = dtype == jnp.float64
    # (distance, witness points, normal): polytope cores (points, segments, boxes,
    # meshes; planes) converge exactly; on a curved surface (ellipsoid, cylinder)
    # GJK stops at the precision's floor, and the witness points, along flat
    # directions of the distance, carry its square root
    if f64:
        tolerance = {False: (1e-12, 1e-12, 1e-9), True: (1e-9, 2e-6, 1e-4)}
    else:
        tolerance = {False: (1e-6, 1e-6, 1e-5), True: (2e-5, 1e-3, 2e-2)}
    models = _row_models(model, col)
    radius = lambda m, g: m.geom_size[g, 0] if m.geom_type[g] in (2, 3) else 0.0  # sphere, capsule
    curved = lambda g: model.geom_type[g] in (4, 5)  # ellipsoid, cylinder
    cores = {}  # each row's model with its spheres' and capsules' radii removed
    for m in models:
        if id(m) not in cores:
            cores[id(m)] = copy.deepcopy(m)
            for g in range(m.ngeom):
                cores[id(m)].geom_size[g, 0] = 0.0 if radius(m, g) else m.geom_size[g, 0]
    separated = swept = 0
    for k in range(n):
        for i, ((g1, g2), (d, p1, p2)) in enumerate(zip(col.geom_ids, _row_reference(models, qs[k], col))):
            m = models[i]
            ours = dist.distance[k, i]
            tol_d, tol_p, tol_n = tolerance[bool(curved(g1) or curved(g2))]
            where = str((col.geom_pairs[i], k, ours, d))
            if d >= 0:
                separated += 1
                assert abs(ours - d) < tol_d, where
                np.testing.assert_allclose(dist.point_a[k, i], p1, atol=tol_p, err_msg=where)
                np.testing.assert_allclose(dist.point_b[k, i], p2, atol=tol_p, err_msg=where)
                if d > 1e-2:
                    n_ref = (p2 - p1) / np.linalg.norm(p2 - p1)
                    np.testing.assert_allclose(dist.normal[k, i], n_ref, atol=tol_n, err_msg=where)
            else:
                # in contact: with the cores (the geoms with their radii removed) apart,
                # the depth is exact, d = core distance − r_a − r_b (the distance to a
                # convex set grows at rate 1 along its normal)
                r = radius(m, g1) + radius(m, g2)
                core = _reference(cores[id(m)], qs[k], [(g1, g2)])[0][0] - r
                if core > -r + 1e-3:
                    swept += 1
                    assert abs(ours - core) < max(tol_d, 1e-6), where
                else:  # the cores overlap: the depth is a bound
                    assert ours <= 1e-6, where
    assert separated > 600 and swept > 10, (separated, swept)


@functools.cache
def _scene_controller(with_collision=True):
    """The shipped scene (the 3-joint arm, a pedestal, a ball and a block) under
    :func:`qpjax.scenarios.arm3_scene_controller`."""
    return arm3_scene_controller(collision=with_collision)


def test_rows_are_the_distance_derivative():
    """Row ``i`` times ``v`` is ``−ḋ_i``: against central differences of
    ``mj_geomDistance`` along random joint velocities (float64 C reference,
    float32 rows)."""
    model, c = _scene_controller()
    col = c.spec.constraints["collision"]
    assert len(set(col.geom_ids)) == 7  # geom pairs; a capsule's samples add rows
    assert len(col.geom_ids) == 7 + 7 * 5 + 5  # 7 capsule sides and link1's
    models = _row_models(model, col)
    rng = np.random.default_rng(0)
    lowered = jax.jit(c.hierarchy)
    params = c.init_params(jnp.float32)
    params["collision"] = params["collision"]._replace(detection_distance=jnp.float32(10.0))
    index = list(c.spec.constraints).index("collision")
    for _ in range(6):
        q = rng.uniform(-1.5, 1.5, 3)
        h = lowered(params, c.make_data(jnp.asarray(q, jnp.float32)))
        G = np.asarray(h.inequalities[index].G)[:, : model.nv]
        base = _row_reference(models, q, col)
        for _ in range(3):
            v = rng.normal(size=3)
            eps = 1e-6
            plus = _row_reference(models, q + eps * v, col)
            minus = _row_reference(models, q - eps * v, col)
            for i in range(len(col.geom_ids)):
                if base[i][0] <= 0:
                    continue
                rate = (plus[i][0] - minus[i][0]) / (2 * eps)
                assert abs(G[i] @ v + rate) < 2e-4 * max(1.0, abs(rate)), (col.geom_pairs[i], G[i] @ v, -rate)


def test_detection_distance_and_switches_without_recompile():
    """Pairs beyond the detection distance give ``h = +inf`` rows; the params
    (margins, gain, active) are traced: one trace for all of them."""
    model, c = _scene_controller()
    col = c.spec.constraints["collision"]
    traces = []

    def lowered(p, d):
        traces.append(1)
        return c.hierarchy(p, d)

    lowered = jax.jit(lowered)
    q = np.array([0.4, 0.9, 1.2])
    data = c.make_data(jnp.asarray(q, jnp.float32))
    index = list(c.spec.constraints).index("collision")
    ref = np.array([d for d, _, _ in _row_reference(_row_models(model, col), q, col)])
    params = c.init_params(jnp.float32)
    for detection, minimum, gain in ((0.1, 0.01, 0.5), (0.2, 0.05, 0.8), (1.0, 0.0, 1.0)):
        p = dict(params)
        p["collision"] = p["collision"]._replace(
            detection_distance=jnp.float32(detection), minimum_distance=jnp.float32(minimum), gain=jnp.float32(gain)
        )
        rows = lowered(p, data).inequalities[index]
        h = np.asarray(rows.h)
        # a row whose distance the joints do not move (a sample on their axes) is dropped
        still = np.abs(np.asarray(rows.G)).max(axis=1) <= 1e-6
        near = (ref <= detection) & ~still
        assert near.any() and (~near).any() or detection == 1.0
        np.testing.assert_allclose(h[near], gain * (ref[near] - minimum) / 0.01, rtol=1e-4)
        assert np.all(np.isposinf(h[~near]))
    p = dict(params)
    p["collision"] = p["collision"]._replace(active=jnp.float32(0.0))
    assert np.all(np.isposinf(np.asarray(lowered(p, data).inequalities[index].h)))
    assert len(traces) == 1


def _min_distances(model, qs, pairs):
    """``(T, B)``: the least ``mj_geomDistance`` over ``pairs`` per tick and robot."""
    return np.array([[min(d for d, _, _ in _reference(model, q, pairs)) for q in row] for row in qs])


@pytest.mark.slow
def test_closed_loop_keeps_the_minimum_distance():
    """16 random tip targets, many behind the ball, the block or in the
    pedestal, 250 ticks of the float32 controller integrated as ``q += dt v``:
    no tick below ``d_min − 1 mm`` by ``mj_geomDistance``, every command
    certified; without the constraint the same targets drive the arm into the
    obstacles."""
    model, c = _scene_controller()
    _, free = _scene_controller(with_collision=False)
    col = c.spec.constraints["collision"]
    rng = np.random.default_rng(7)
    B, T = 16, 250
    targets = np.column_stack([rng.uniform(0.1, 0.45, B), rng.uniform(-0.35, 0.3, B), rng.uniform(0.0, 0.55, B)])
    q0 = np.tile([0.0, -0.3, 0.6], (B, 1))

    def rollout(ctrl):
        def tick(q, target):
            p = ctrl.init_params(jnp.float32)
            p["reach"] = p["reach"]._replace(target=target)
            cmd = ctrl.solve(p, ctrl.make_data(q))
            return q + 0.01 * cmd.joint_velocity, (q, cmd.status)

        def run(q, target):
            return jax.lax.scan(lambda q, _: tick(q, target), q, None, length=T)[1]

        qs, status = jax.jit(jax.vmap(run))(jnp.asarray(q0, jnp.float32), jnp.asarray(targets, jnp.float32))
        return np.swapaxes(np.asarray(qs, np.float64), 0, 1), np.asarray(status).T

    qs, status = rollout(c)
    assert np.all(status == int(qpjax.Status.SOLUTION_FOUND)), np.unique(status, return_counts=True)
    least = _min_distances(model, qs[::2], col.geom_ids)
    assert least.min() >= 0.01 - 1e-3, least.min()
    qs_free, _ = rollout(free)
    assert _min_distances(model, qs_free[::5], col.geom_ids).min() < 0.0


@pytest.mark.slow
def test_gradient_through_the_constraint():
    """The command's derivative in ``minimum_distance`` where a collision row is
    active, against central differences of the jitted solve (float64)."""
    model, c = _scene_controller()
    params = c.init_params(jnp.float64)
    params["reach"] = params["reach"]._replace(target=jnp.array([0.3, -0.25, 0.1]))  # the block's centre
    q = jnp.asarray([-0.946, -0.13, 0.506], jnp.float64)  # a collision row binds
    data = c.make_data(q)

    def velocity(dmin):
        p = dict(params)
        p["collision"] = p["collision"]._replace(minimum_distance=dmin, detection_distance=jnp.asarray(0.5))
        return c.solve(p, data).joint_velocity

    f = jax.jit(velocity)
    dmin = jnp.asarray(0.03)
    h = 1e-5
    fd = (f(dmin + h) - f(dmin - h)) / (2 * h)
    g = jax.jit(jax.jacrev(velocity))(dmin)
    assert np.abs(np.asarray(fd)).max() > 1e-2  # a collision row is active
    np.testing.assert_allclose(np.asarray(g), np.asarray(fd), rtol=1e-3, atol=1e-4)


def test_bad_pairs_are_refused_early():
    model = models.load("arm3_scene")

    def add(constraint):
        ctrl = qpjax.KinematicTreeController(model, dt=0.01)
        ctrl.add_task("posture", qpjax.tasks.JointPositionTask())
        ctrl.add_constraint("collision", constraint)

    with pytest.raises(ModelError, match="neither a geom nor a body.*pedestal"):
        add(CollisionAvoidanceConstraint([("link3", "table")]))
    with pytest.raises(ConfigurationError, match="no geom pair"):
        add(CollisionAvoidanceConstraint([("link2", "link3")]))  # parent and child
    with pytest.raises(ConfigurationError, match="gain"):
        CollisionAvoidanceConstraint([("link3", "ball")], gain=0.0)
    with pytest.raises(ConfigurationError, match="minimum_distance < detection_distance"):
        CollisionAvoidanceConstraint([("link3", "ball")], minimum_distance=0.2, detection_distance=0.1)
    hfield = mujoco.MjModel.from_xml_string(
        """<mujoco><asset><hfield name="h" nrow="2" ncol="2" size="1 1 0.1 0.1"/></asset><worldbody>
        <geom name="ground" type="hfield" hfield="h"/><body name="b"><joint name="j" type="slide"/>
        <geom name="s" type="sphere" size="0.1"/></body></worldbody></mujoco>"""
    )
    ctrl = qpjax.KinematicTreeController(hfield, dt=0.01)
    ctrl.add_task("posture", qpjax.tasks.JointPositionTask())
    with pytest.raises(ModelError, match="'ground' is a hfield"):
        ctrl.add_constraint("collision", CollisionAvoidanceConstraint([("s", "ground")]))
    # planes are static in MuJoCo (its body filter drops a pair of them); given by id, refused
    planes = mujoco.MjModel.from_xml_string(
        """<mujoco><worldbody><geom name="floor" type="plane" size="1 1 0.1"/>
        <geom name="tray" type="plane" size="1 1 0.1" pos="0 0 1"/></worldbody></mujoco>"""
    )
    with pytest.raises(ModelError, match="'floor' and 'tray' are both planes"):
        distance.least_distance(planes, [(0, 1)])


@pytest.mark.slow  # a controller of its own; the hierarchy's bad numbers are in the fast tier
def test_bad_numbers_give_a_status_and_a_safe_command():
    """NaN margins, an arm deep inside the ball (rows that no velocity within the
    limits meets) and a NaN state: finite commands, never a ``SOLUTION_FOUND``
    whose command breaks a collision row; a NaN param or state is never solved."""
    model, c = _scene_controller()
    col = c.spec.constraints["collision"]
    index = list(c.spec.constraints).index("collision")
    solve, lowered = jax.jit(c.solve), jax.jit(c.hierarchy)
    params = c.init_params(jnp.float32)
    inside = jnp.asarray([0.45, -0.3, 0.6], jnp.float32)  # forearm 4 cm into the ball
    clear = jnp.asarray([0.0, -0.3, 0.6], jnp.float32)
    nan = dict(params)
    nan["collision"] = params["collision"]._replace(minimum_distance=jnp.float32(np.nan))
    far = dict(params)
    far["collision"] = params["collision"]._replace(
        detection_distance=jnp.float32(np.inf), minimum_distance=jnp.float32(0.3)
    )
    cases = [
        (params, inside, "inside"),
        (nan, clear, "nan param"),
        (far, clear, "every row on, d_min beyond every pair"),
        (params, jnp.asarray([np.nan, 0.0, 0.0], jnp.float32), "nan state"),
    ]
    for p, q, what in cases:
        data = c.make_data(q)
        cmd = solve(p, data)
        v = np.asarray(cmd.joint_velocity)
        assert np.all(np.isfinite(v)), what
        if what.startswith("nan"):
            assert int(cmd.status) != int(qpjax.Status.SOLUTION_FOUND), what
        if int(cmd.status) == int(qpjax.Status.SOLUTION_FOUND):
            rows = lowered(p, data).inequalities[index]
            G, h = np.asarray(rows.G)[:, : model.nv], np.asarray(rows.h)
            assert np.all(G @ v <= h + 1e-3 * (1 + np.abs(h))), what
    assert len(col.geom_ids) == 47


@pytest.mark.slow
def test_torque_controller_keeps_the_rows_on_the_next_velocity():
    """With joint forces the rows act on the next velocity ``q̇ + dt M⁻¹ τ``
    (C MuJoCo's mass matrix): an arm moving towards the ball at 1.2× what the
    damper allows is braked by the torque it is commanded; the same arm
    without the constraint (torque target 0) keeps its velocity and breaks the
    row. At 1.5× the brake needs 41 N·m of a 20 N·m joint: no solution, and the
    command is the bias force alone."""
    model = models.load("arm3_scene")
    built = {}
    for collision in (True, False):
        ctrl = qpjax.KinematicTreeController(model, dt=0.01, force_output=True)
        ctrl.add_task("torque", qpjax.tasks.JointForceTask(), priority=0)
        if collision:
            ctrl.add_constraint("collision", CollisionAvoidanceConstraint(ARM3_SCENE_PAIRS))
        built[collision] = ctrl.build()
    c = built[True]
    index = list(c.spec.constraints).index("collision")
    q = np.array([0.9, -0.3, 0.2])  # the arm 4.4 cm from the ball
    params = c.init_params(jnp.float64)
    hierarchy = jax.jit(c.hierarchy)
    rows = hierarchy(params, c.make_data(jnp.asarray(q))).inequalities[index]
    G, h = np.asarray(rows.G)[:, : model.nv], np.asarray(rows.h)
    i = int(np.argmin(np.where(np.isfinite(h), h, np.inf)))
    fast = c.make_data(jnp.asarray(q), jnp.asarray(1.5 * h[i] * G[i] / (G[i] @ G[i])))
    qvel = 1.2 * h[i] * G[i] / (G[i] @ G[i])  # G_i q̇ = 1.2 h_i
    data = c.make_data(jnp.asarray(q), jnp.asarray(qvel))
    rows = hierarchy(params, data).inequalities[index]
    G, h = np.asarray(rows.G)[:, : model.nv], np.asarray(rows.h)
    d = mujoco.MjData(model)
    d.qpos[:], d.qvel[:] = q, qvel
    mujoco.mj_forward(model, d)
    M = np.zeros((model.nv, model.nv))
    mujoco.mj_fullM(model, d, M)
    for collision, ctrl in built.items():
        cmd = jax.jit(ctrl.solve)(ctrl.init_params(jnp.float64), data)
        assert int(cmd.status) == int(qpjax.Status.SOLUTION_FOUND)
        tau = np.asarray(cmd.joint_force) - d.qfrc_bias  # the command includes the bias force
        v_next = qvel + 0.01 * np.linalg.solve(M, tau)
        np.testing.assert_allclose(np.asarray(cmd.joint_velocity), v_next, atol=1e-8)
        if collision:
            assert np.all(G @ v_next <= h + 1e-6)
        else:
            assert G[i] @ v_next > h[i] * 1.15
    cmd = jax.jit(c.solve)(params, fast)
    assert int(cmd.status) == int(qpjax.Status.NO_SOLUTION)
    d.qvel[:] = np.asarray(fast.qvel)
    mujoco.mj_forward(model, d)
    np.testing.assert_allclose(np.asarray(cmd.joint_force), d.qfrc_bias, atol=1e-8)


@pytest.mark.slow
def test_arm_reach_scene_counts_contacts_and_the_layer_keeps_clear():
    """``ArmReach("arm3_scene")``: ``metrics["contact"]`` is C MuJoCo's least
    ``mj_geomDistance`` over the scene's pairs below 0, ``range_violation`` and
    ``velocity_violation`` the model's joint ranges and ``velocity_limit`` broken
    at the step's end; with random actions, raw torques drive links into the
    obstacles and joints past their velocity limits, and the action layer (its
    collision avoidance and joint limits) never does."""
    from qpjax.envs import make_core

    model = models.load("arm3_scene")
    pairs = CollisionAvoidanceConstraint(ARM3_SCENE_PAIRS)
    ctrl = qpjax.KinematicTreeController(model, dt=0.01)
    ctrl.add_task("posture", qpjax.tasks.JointPositionTask())
    ctrl.add_constraint("collision", pairs)
    ids = list(dict.fromkeys(ctrl.build().spec.constraints["collision"].geom_ids))
    envs, steps = 8, 80
    for name in ("ArmReach", "ArmReachTwist"):
        env = make_core(name, robot="arm3_scene")

        @jax.jit
        def run(key, env=env):
            state = jax.vmap(env.reset)(jax.random.split(key, envs))

            def tick(state, k):
                a = jax.random.uniform(k, (envs, env.action_size), minval=-1.0, maxval=1.0)
                state = jax.vmap(env.step)(state, a)
                m, data = state.metrics, state.pipeline_state
                return state, (m["contact"], m["range_violation"], m["velocity_violation"], data.qpos, data.qvel)

            return jax.lax.scan(tick, state, jax.random.split(key, steps))[1]

        contact, beyond, fast, qs, qds = (np.asarray(a) for a in run(jax.random.PRNGKey(0)))
        vmax = model.numeric("velocity_limit").data
        low, high = model.jnt_range.T
        np.testing.assert_array_equal(fast > 0, np.any(np.abs(qds) > 1.01 * vmax, axis=-1))
        np.testing.assert_array_equal(beyond > 0, np.any((qs < low - 1e-3) | (qs > high + 1e-3), axis=-1))
        least = _min_distances(model, qs.astype(np.float64), ids)
        # the env's geom poses are those its last 2 ms physics substep started from (as
        # its observation's): no verdict within the 3 mm a link moves in one substep
        sure = np.abs(least) > 3e-3
        np.testing.assert_array_equal((contact > 0)[sure], (least < 0)[sure])
        if name == "ArmReach":
            assert contact.sum() > 0 and fast.sum() > 0
        else:
            assert contact.sum() == 0 and least.min() >= 0.01 - 1e-3, least.min()
            assert fast.sum() == 0 and beyond.sum() == 0 and np.all(np.abs(qds) <= 1.01 * vmax)
