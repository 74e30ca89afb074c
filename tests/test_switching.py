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
def test_switching_equals_rebuilding_with_one_compilation():
    full, model = build()
    B = 3
    q = jnp.asarray(model.key_qpos[0] + np.array([[0.1, -0.2, 0.3], [0.0, 0.1, -0.1], [-0.2, 0.2, 0.1]]))
    data = jax.vmap(full.make_data)(q)
    p = jax.tree.map(lambda a: jnp.broadcast_to(jnp.asarray(a, jnp.float64), (B,) + np.shape(a)), full.init_params())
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
    off = jnp.asarray([1.0, 0.0, 1.0])  # per environment: the second one switches the element off
    for name, scale in (("posture", 0.05), ("velocity", 1.0)):
        p_case = dict(p)
        p_case["reach"] = p["reach"]._replace(
            target=jnp.asarray(np.array(tips) + scale * offsets),
            selection=jnp.broadcast_to(jnp.asarray([1.0, 1.0, 0.0]), (B, 3)),
        )
        p_case["posture"] = p["posture"]._replace(target=jnp.broadcast_to(jnp.asarray([0.5, -0.5, 0.5]), (B, 3)))
        both = solve(p_case, data)
        switched = solve(dict(p_case, **{name: p_case[name]._replace(active=off)}), data)
        rebuilt, _ = build(with_posture=name != "posture", with_velocity=name != "velocity")
        ref = jax.jit(jax.vmap(rebuilt.solve))({k: v for k, v in p_case.items() if k != name}, data)
        np.testing.assert_array_equal(np.asarray(switched.status), int(qpjax.Status.SOLUTION_FOUND))
        np.testing.assert_allclose(switched.joint_velocity[1], ref.joint_velocity[1], rtol=1e-6, atol=1e-7)
        for i in (0, 2):  # the others keep the element
            np.testing.assert_allclose(switched.joint_velocity[i], both.joint_velocity[i], rtol=1e-9, atol=1e-10)
        # switching it off changes the answer (the element mattered)
        assert np.max(np.abs(np.asarray(switched.joint_velocity[1] - both.joint_velocity[1]))) > 1e-3, name
    assert len(traces) == 1  # one trace, one compilation for every combination
