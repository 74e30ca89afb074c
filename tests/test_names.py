"""One name per concept: the renamed public names keep working with a
``DeprecationWarning`` that names the new one, and a task or constraint added to
two controllers is bound to each (what ``bind`` resolves is the controller's)."""

import warnings

import jax.numpy as jnp
import numpy as np
import pytest

import qpjax
from qpjax import constraints, kinematics, models, tasks
from qpjax.constraints import joint
from qpjax.tasks.vehicle import VehicleVelocityParams


def _warns(match):
    return pytest.warns(DeprecationWarning, match=match)


def test_solver_options_old_names():
    with _warns(r"SolverOptions\(tolerance=...\) is now SolverOptions\(stop_tolerance=...\)"):
        o = qpjax.SolverOptions(tolerance=1e-6)
    assert o.stop_tolerance == 1e-6
    with _warns("band_width"):
        assert qpjax.SolverOptions(band=1e-4).band_width == 1e-4
    with _warns("active_multiplier"):
        assert qpjax.SolverOptions(active_tolerance=1e-2).active_multiplier == 1e-2
    with _warns(r"SolverOptions.tolerance is now stop_tolerance"):
        assert o.tolerance == 1e-6
    with pytest.raises(AttributeError):
        o.no_such_option  # noqa: B018
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # the new names warn about nothing
        qpjax.SolverOptions(stop_tolerance=1e-6, band_width=1e-4, active_multiplier=1e-2)


def test_vehicle_velocity_damping_old_names():
    p = VehicleVelocityParams(*(jnp.zeros(6),) * 4, jnp.ones(()), jnp.ones(6))
    with _warns(r"VehicleVelocityParams.gain is now VehicleVelocityParams.damping"):
        q = p._replace(gain=jnp.full(6, 3.0), quadratic_damping=jnp.full(6, 2.0))
    np.testing.assert_array_equal(q.damping, 3.0)
    np.testing.assert_array_equal(q.quadratic_drag, 2.0)
    with _warns("damping"):
        np.testing.assert_array_equal(q.gain, 3.0)
    assert "gain" not in VehicleVelocityParams._fields


def test_renamed_helpers():
    with _warns("JointBoundsParams"):
        assert joint.JointRangeParams is joint.JointBoundsParams
    with _warns("JointMaximumParams"):
        assert joint.JointLimitParams is joint.JointMaximumParams
    with _warns("blank_data"):
        assert kinematics.make_data is kinematics.blank_data
    ctrl = qpjax.KinematicTreeController(models.load("arm3"), dt=0.01)
    with _warns("frame_index"):
        i = ctrl.ctx.frame("tip")
    assert i == ctrl.ctx.frame_index("tip")


def test_an_element_in_two_controllers_is_bound_to_each():
    posture, position = tasks.JointPositionTask(), constraints.JointPositionConstraint()
    builders = []
    for name in ("arm3", "panda"):
        b = qpjax.KinematicTreeController(models.load(name), dt=0.01)
        b.add_task("posture", posture).add_constraint("position", position)
        builders.append(b)
    small, big = (b.build() for b in builders)  # built after both were added
    for c, nc in ((small, 3), (big, 7)):
        p = c.init_params()
        assert p["posture"].target.shape == (nc,)
        np.testing.assert_allclose(p["position"].upper, c.model.jnt_range[:nc, 1])
    assert not [k for k in vars(posture) if k.startswith("_")]  # the user's instance holds no binding
    assert small.frame_index("world") == 0
    with pytest.raises(qpjax.errors.ConfigurationError, match="tcp"):
        small.frame_index("tcp")
