"""Switching tasks and constraints on and off between ticks (the seed's
activate/deactivate) through the traced ``active`` flag of their params:
the answer equals that of a controller built without the element, per
environment under ``vmap``, with one compilation for every combination.
Reference: the rebuilt controllers (float64)."""

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest

import qpjax
from qpjax import constraints as C
from qpjax import models
from qpjax import tasks as T


def build(with_posture=True, with_velocity=True):
    """The 3-joint arm: tip position (level 0) over posture (level 1), joint limits."""
    model = models.arm3()
    ctrl = qpjax.KinematicTreeController(model, dt=0.01)
    ctrl.add_task("reach", T.BodyPositionTask("tip"), priority=0)
    if with_posture:
        ctrl.add_task("posture", T.JointPositionTask(), priority=1, weight=0.1)
    ctrl.add_constraint("position", C.JointPositionConstraint())
    if with_velocity:
        ctrl.add_constraint("velocity", C.JointVelocityConstraint())
    return ctrl.build(), model


@pytest.mark.slow  # the per-class switch is in the fast tier: tests/test_contract.py
@pytest.mark.parametrize("dtype", [jnp.float64, jnp.float32])
def test_switching_equals_rebuilding_with_one_compilation(dtype):
    """Also in float32, where a lowest level switched off must not move the
    answer along the directions the levels above leave free."""
    full, model = build()
    B = 3
    q = jnp.asarray(model.key_qpos[0] + np.array([[0.1, -0.2, 0.3], [0.0, 0.1, -0.1], [-0.2, 0.2, 0.1]]), dtype)
    data = jax.vmap(full.make_data)(q)
    p = jax.tree.map(lambda a: jnp.broadcast_to(jnp.asarray(a, dtype), (B,) + np.shape(a)), full.init_params(dtype))
    # targets in x and y only (the posture has a null space); near for the posture check (no limit
    # binds), far for the velocity check (limits bind)
    d = mujoco.MjData(model)
    tips = []
    for qi in np.asarray(q):
        d.qpos[:] = qi
        mujoco.mj_kinematics(model, d)
        tips.append(d.site("tip").xpos.copy())
    offsets = np.array([[0.08, -0.06, 0.0], [-0.12, 0.05, 0.0], [0.05, 0.1, 0.0]])
    traces = []

    def solve(params, d):
        traces.append(1)
        return full.solve(params, d)

    solve = jax.jit(jax.vmap(solve))
    off = jnp.asarray([1.0, 0.0, 1.0], dtype)  # per environment: the second one switches the element off
    tol = dict(rtol=1e-6, atol=1e-7) if dtype == jnp.float64 else dict(rtol=1e-5, atol=1e-5)
    for name, scale in (("posture", 0.05), ("velocity", 1.0)):
        p_case = dict(p)
        p_case["reach"] = p["reach"]._replace(
            target=jnp.asarray(np.array(tips) + scale * offsets, dtype),
            selection=jnp.broadcast_to(jnp.asarray([1.0, 1.0, 0.0], dtype), (B, 3)),
        )
        p_case["posture"] = p["posture"]._replace(target=jnp.broadcast_to(jnp.asarray([0.5, -0.5, 0.5], dtype), (B, 3)))
        both = solve(p_case, data)
        switched = solve(dict(p_case, **{name: p_case[name]._replace(active=off)}), data)
        rebuilt, _ = build(with_posture=name != "posture", with_velocity=name != "velocity")
        ref = jax.jit(jax.vmap(rebuilt.solve))({k: v for k, v in p_case.items() if k != name}, data)
        np.testing.assert_array_equal(np.asarray(switched.status), int(qpjax.Status.SOLUTION_FOUND))
        np.testing.assert_allclose(switched.joint_velocity[1], ref.joint_velocity[1], **tol)
        for i in (0, 2):  # the others keep the element
            np.testing.assert_array_equal(switched.joint_velocity[i], both.joint_velocity[i])
        # switching it off changes the answer (the element mattered)
        assert np.max(np.abs(np.asarray(switched.joint_velocity[1] - both.joint_velocity[1]))) > 1e-3, name
    assert len(traces) == 1  # one trace, one compilation for every combination


@pytest.mark.slow
@pytest.mark.parametrize("dtype", [np.float32, np.float64])
def test_a_lowest_level_of_zero_weight_or_zero_rows_equals_its_absence(dtype):
    """Solver level, random 2-level hierarchies with active bounds: level 1 with
    weight 0, or with its rows zeroed (what a switched-off task lowers to),
    gives the answer of the hierarchy without it: the redundancy level 0
    leaves is resolved by the same rule."""
    from qpjax.testing.random_hierarchy import random_hierarchy

    problems = [random_hierarchy(0, seed, dtype) for seed in range(24)]
    stack = lambda trees: jax.tree.map(lambda *a: np.stack(a), *trees)
    solve = jax.jit(jax.vmap(lambda lv, iq: qpjax.solve_hierarchy(lv, iq)))
    absent = solve(stack([[lv[0]] for lv, _, _ in problems]), stack([iq for _, iq, _ in problems]))
    for switch in ("weight", "rows"):
        levels = []
        for lv, _, _ in problems:
            (t,) = lv[1]
            off = t._replace(weight=0 * t.weight) if switch == "weight" else t._replace(A=0 * t.A, b=0 * t.b)
            levels.append([lv[0], [off]])
        sol = solve(stack(levels), stack([iq for _, iq, _ in problems]))
        same = np.asarray(absent.status) == qpjax.Status.SOLUTION_FOUND
        assert same.mean() > 0.9
        np.testing.assert_array_equal(np.asarray(sol.status)[same], qpjax.Status.SOLUTION_FOUND)
        np.testing.assert_array_equal(np.asarray(sol.x)[same], np.asarray(absent.x)[same])
