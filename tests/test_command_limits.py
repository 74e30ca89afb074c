"""The physical limits a controller's constraints stand for, checked on its
command in their own units: no command called solved beyond a joint velocity
or force limit by more than 1e-3 of the limit (float32), and a level whose
answer is beyond one is not counted as solved (the command is the deepest
level's within the limits). References: the limits as given, and C MuJoCo's
bias force (``mj_rne``) for the force limits."""

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest

import qpjax
from qpjax import constraints as C
from qpjax import models
from qpjax import tasks as T

F32 = np.float32
B = 48
V_MAX = 0.5


@pytest.fixture(scope="module")
def arm():
    model = models.arm3()
    ctrl = qpjax.KinematicTreeController(model, dt=0.01, force_output=True)
    ctrl.add_task("reach", T.BodyPositionTask(_tip(model)), priority=0)
    ctrl.add_task("posture", T.JointPositionTask(), priority=1, weight=0.1)
    ctrl.add_constraint("velocity", C.JointVelocityConstraint(max_velocity=V_MAX))
    ctrl.add_constraint("force", C.JointForceConstraint())
    return model, ctrl.build()


def _tip(model):
    return mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_BODY, model.nbody - 1)


def _batch(model, c, seed):
    rng = np.random.default_rng(seed)
    lo, hi = model.jnt_range[:, 0], model.jnt_range[:, 1]
    q = rng.uniform(0.8 * lo, 0.8 * hi, size=(B, model.nq))
    qd = rng.normal(scale=0.3, size=(B, model.nv))
    p = jax.tree.map(lambda a: jnp.broadcast_to(a, (B,) + a.shape), c.init_params(F32))
    targets = rng.uniform(-0.6, 0.6, size=(B, 3))  # many out of reach: the velocity rows saturate
    p["reach"] = p["reach"]._replace(target=jnp.asarray(targets, F32), gain=jnp.full((B,), 50.0, F32))
    data = jax.vmap(c.make_data)(jnp.asarray(q, F32), jnp.asarray(qd, F32))
    return q, qd, p, data


@pytest.mark.slow
def test_no_solved_command_beyond_a_limit_in_its_own_units(arm):
    model, c = arm
    q, qd, p, data = _batch(model, c, seed=0)
    cmd = jax.jit(jax.vmap(c.solve))(p, data)
    status = np.asarray(cmd.status)
    sent = (status != qpjax.Status.NO_SOLUTION) | np.asarray(cmd.uncertified)
    assert sent.mean() >= 0.9
    v = np.asarray(cmd.joint_velocity, np.float64)
    assert np.all(np.isfinite(v))
    assert np.all(np.abs(v[sent]) <= V_MAX * (1 + 1e-3))
    assert np.mean(np.any(np.abs(v[sent]) >= 0.99 * V_MAX, axis=1)) >= 0.3  # limits reached: not vacuous
    # the force limits hold on the command, τ + bias (include_bias_force_in_command)
    force = c.init_params(np.float64)["force"]
    lo, hi = np.asarray(force.lower), np.asarray(force.upper)
    assert np.all(np.isfinite(lo)) and np.all(np.isfinite(hi))
    tau = np.asarray(cmd.joint_force, np.float64)[sent]
    margin = 1e-3 * np.maximum(np.abs(lo), np.abs(hi))
    assert np.all(tau <= hi + margin) and np.all(tau >= lo - margin)


@pytest.mark.slow
def test_a_level_beyond_a_limit_is_not_solved_and_the_level_above_is_sent(arm):
    """The solver's answers replaced by hand: level 1 beyond the velocity limit
    gives PARTIAL with level 0's answer; level 0 beyond it gives NO_SOLUTION and
    the fallback; an uncertified iterate beyond it is not sent."""
    model, c = arm
    _, _, p, data = _batch(model, c, seed=1)
    p1, d1 = jax.tree.map(lambda a: a[0], p), jax.tree.map(lambda a: a[0], data)
    _, h, params, state, state_ok = c._lower(p1, d1)
    sol = qpjax.solve_hierarchy(h.levels, h.inequalities, h.equalities, options=c.options)
    n = sol.x.shape[0]
    iv = np.asarray(c.variables.offset("joint_velocity")) + np.arange(model.nv)
    inside = np.zeros(n, F32)
    inside[iv] = 0.4 * V_MAX
    beyond = inside.copy()
    beyond[iv[0]] = V_MAX * (1 + 3e-3)
    solved2 = jnp.array([True, True])

    def limited(level_x, solved, x, uncertified=False):
        s = sol._replace(
            level_x=jnp.asarray(level_x, F32),
            level_solved=solved,
            num_levels_solved=jnp.sum(jnp.cumprod(solved.astype(jnp.int32))),
            x=jnp.asarray(x, F32),
            uncertified=jnp.bool_(uncertified),
        )
        return c._limited(params, state, state_ok, h.levels, s)

    ok = limited([inside, inside * 0.5], solved2, inside * 0.5)
    assert int(ok.status) == qpjax.Status.SOLUTION_FOUND and int(ok.num_levels_solved) == 2
    np.testing.assert_array_equal(np.asarray(ok.x), inside * 0.5)
    low = limited([inside, beyond], solved2, beyond)
    assert int(low.status) == qpjax.Status.PARTIAL_SOLUTION_FOUND and int(low.num_levels_solved) == 1
    np.testing.assert_array_equal(np.asarray(low.x), inside)
    assert list(np.asarray(low.level_solved)) == [True, False]
    top = limited([beyond, inside], solved2, inside)
    assert int(top.status) == qpjax.Status.NO_SOLUTION and not bool(top.sent)
    assert not np.any(np.asarray(top.x))
    none = jnp.array([False, False])
    unc = limited([inside, inside], none, inside, uncertified=True)
    assert int(unc.status) == qpjax.Status.NO_SOLUTION and bool(unc.uncertified) and bool(unc.sent)
    unc_beyond = limited([beyond, beyond], none, beyond, uncertified=True)
    assert not bool(unc_beyond.uncertified) and not bool(unc_beyond.sent)
    # the task errors are those of the command sent: sqrt(Σ w r² / max w) per level
    for k, level in enumerate(h.levels):
        terms = level if isinstance(level, (list, tuple)) else [level]
        r2 = [(np.broadcast_to(np.asarray(t.weight), t.b.shape), np.asarray(t.A @ low.x - t.b)) for t in terms]
        w_max = max(np.max(w) for w, _ in r2)
        expect = np.sqrt(sum(np.sum(w * r**2) for w, r in r2) / w_max)
        np.testing.assert_allclose(float(low.task_error[k]), expect, rtol=1e-4)
