"""What a controller is given is checked where it is given: a clear
:class:`qpjax.QpjaxError` naming the problem and what to pass instead (eager
values), or an invalid element whose level is not solved (traced values)."""

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest

import qpjax
import qpjax.errors
from qpjax import constraints as C
from qpjax import tasks as T


@pytest.fixture(scope="module")
def arm():
    model = qpjax.models.arm3()
    tip = mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_BODY, model.nbody - 1)
    b = qpjax.KinematicTreeController(model, dt=0.01)
    b.add_task("reach", T.BodyPoseTask(tip), priority=0)
    b.add_task("posture", T.JointPositionTask(), priority=1, weight=0.1)
    b.add_constraint("velocity", C.JointVelocityConstraint())
    c = b.build()
    return model, c, c.init_params(np.float32), c.make_data(np.asarray(model.qpos0, np.float32))


def test_solve_takes_an_mjx_data_of_the_model(arm):
    model, c, p, _ = arm
    with pytest.raises(qpjax.QpjaxError, match=r"mujoco.MjData: pass controller.make_data"):
        c.solve(p, mujoco.MjData(model))
    with pytest.raises(qpjax.QpjaxError, match=r"mjx.Data"):
        c.solve(p, {"qpos": np.zeros(model.nq)})
    other = qpjax.models.panda()
    d_other = qpjax.kinematics.blank_data(qpjax.kinematics.put_model(other))
    message = r"data.qpos has shape \(7,\); this model has qpos of shape \(3,\)"
    with pytest.raises(qpjax.errors.ShapeError, match=message):
        c.solve(p, d_other)


def test_make_data_checks_lengths(arm):
    model, c, _, _ = arm
    with pytest.raises(qpjax.errors.ShapeError, match=r"qpos has shape \(4,\); this model's is \(3,\)"):
        c.make_data(np.zeros(model.nq + 1))
    with pytest.raises(qpjax.errors.ShapeError, match=r"qvel has shape \(2, 3\)"):
        c.make_data(np.zeros(model.nq), np.zeros((2, model.nv)))


def test_values_that_are_no_params_raise_where_known(arm):
    _, c, p, d = arm
    cases = [
        ("posture", dict(active=2.0), r"active must be in \[0, 1\]"),
        ("posture", dict(active=-0.5), r"active must be in \[0, 1\]"),
        ("posture", dict(weight=-1.0), r"weight must be >= 0"),
        ("reach", dict(orientation_target=np.zeros(4, np.float32)), r"is no rotation"),
    ]
    for name, change, message in cases:
        with pytest.raises(qpjax.errors.ConfigurationError, match=message):
            c.solve(dict(p, **{name: p[name]._replace(**change)}), d)


@pytest.mark.slow
def test_traced_values_that_are_no_params_leave_their_level_unsolved(arm):
    """The same values under jit: the element is invalid, its level (1) not solved."""
    _, c, p, d = arm
    solve = jax.jit(c.solve)
    assert int(solve(p, d).status) == qpjax.Status.SOLUTION_FOUND
    for change in (dict(active=2.0), dict(active=-0.5), dict(weight=-1.0)):
        cmd = solve(dict(p, posture=p["posture"]._replace(**change)), d)
        assert int(cmd.status) == qpjax.Status.PARTIAL_SOLUTION_FOUND, change
        assert list(np.asarray(cmd.level_solved)) == [True, False]
        assert np.all(np.isfinite(np.asarray(cmd.joint_velocity)))


def test_a_per_joint_param_of_the_wrong_length_is_a_shape_error(arm):
    model, c, p, d = arm
    wrong = dict(p, posture=p["posture"]._replace(gain=jnp.ones(model.nv + 2, jnp.float32)))
    for solve in (c.solve, jax.jit(c.solve)):
        with pytest.raises(qpjax.errors.ShapeError, match=r"params\['posture'\] do not fit its rows .*gain=\(5,\)"):
            solve(wrong, d)


@pytest.mark.slow
def test_float64_without_x64_warns_once_and_x64_after_build_works(python_process):
    """In a fresh process (the suite runs with x64 on): float64 params without x64
    give one warning, not one per array; enabling x64 after the build works (the
    device model is put again at the new widths) and gives float64 commands."""
    code = (
        "import warnings, qpjax, jax, numpy as np\n"
        "from qpjax import tasks\n"
        "b = qpjax.KinematicTreeController(qpjax.models.load('arm3'), dt=0.01)\n"
        "b.add_task('reach', tasks.BodyPositionTask('tip')); b.add_task('p', tasks.JointPositionTask(), priority=1)\n"
        "c = b.build()\n"
        "solve = jax.jit(c.solve)\n"
        "with warnings.catch_warnings(record=True) as w:\n"
        "    warnings.simplefilter('always')\n"
        "    p = c.init_params(np.float64)\n"
        "print('warnings', len(w), 'x64' in str(w[0].message) if w else None)\n"
        "print('status32', int(solve(p, c.make_data()).status))\n"
        "jax.config.update('jax_enable_x64', True)\n"
        "cmd = solve(c.init_params(np.float64), c.make_data(np.asarray(c.model.qpos0)))\n"
        "print('status64', int(cmd.status), cmd.joint_velocity.dtype)\n"
    )
    out = python_process(code)
    assert "warnings 1 True" in out.stdout
    assert "status32 0" in out.stdout and "status64 0 float64" in out.stdout
