"""One contract for every task and constraint class, checked the same way.

Each element is built alone into a controller (a constraint beside a joint
velocity task) and lowered at a random state (``controller.hierarchy``):

* shapes: ``A (m, n)``, ``b (m,)`` / ``G (p, n)``, ``h (p,)``, all finite;
* Jacobian: every row, on the element's variable, is parallel to the row of
  the physical quantity it acts on, from C MuJoCo by central finite
  differences (frame position and rotation under ``mj_kinematics``, the
  thrusters' wrench from ``mj_fwdActuation``), with a nonzero factor;
* selection: a zero selection zeroes every row (``A`` and ``b``);
* ``active = 0``: a task's rows are zero, a constraint's bounds ``+inf``;
* no recompile: new targets, weights, selections and ``active`` reuse one trace.
"""

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest

import qpjax
from qpjax import constraints as C
from qpjax import models
from qpjax import tasks as T
from qpjax.variables import JOINT_FORCE, JOINT_VELOCITY

EPS = 1e-6


def _frame_jacobians(model, q, site="tip"):
    """``(J_p, J_r) (3, nv)`` of a site's world position and rotation, by central
    differences of C MuJoCo's kinematics."""
    d = mujoco.MjData(model)

    def pose(qq):
        d.qpos[:] = qq
        mujoco.mj_kinematics(model, d)
        return d.site(site).xpos.copy(), d.site(site).xmat.reshape(3, 3).copy()

    Jp, Jr = np.zeros((3, model.nv)), np.zeros((3, model.nv))
    for j in range(model.nv):
        e = np.zeros(model.nq)
        e[j] = EPS
        (p1, R1), (p0, R0) = pose(q + e), pose(q - e)
        Jp[:, j] = (p1 - p0) / (2 * EPS)
        dR = R1 @ R0.T
        Jr[:, j] = np.array([dR[2, 1] - dR[1, 2], dR[0, 2] - dR[2, 0], dR[1, 0] - dR[0, 1]]) / (4 * EPS)
    return Jp, Jr


def _thruster_wrenches(model, q, body="hull"):
    """``(6, nt)`` world wrench on the vehicle (force; torque about its origin) per
    unit command of each thruster, from C MuJoCo's actuator forces."""
    d = mujoco.MjData(model)
    d.qpos[:] = q
    mujoco.mj_forward(model, d)
    R = d.body(body).xmat.reshape(3, 3)
    W = np.zeros((6, model.nu))
    for i in range(model.nu):
        d.ctrl[:] = 0.0
        d.ctrl[i] = 1.0
        mujoco.mj_fwdActuation(model, d)
        f = d.qfrc_actuator[:6].copy()  # free joint: world force, torque in the body frame
        W[:, i] = np.concatenate([f[:3], R @ f[3:]])
    return W


def _twist(m, q):
    return np.vstack(_frame_jacobians(m, q))


def _joints(m, q):
    return np.eye(m.nv)


def _two_sided(rows):
    return lambda m, q: np.vstack([rows(m, q), -rows(m, q)])


def _distance_rows(m, q, pairs=((2, 0),)):
    """``(p, nv)`` ``−∂d/∂q`` of each geom pair's ``mj_geomDistance`` (central differences)."""
    d = mujoco.MjData(m)

    def dist(qq):
        d.qpos[:] = qq
        mujoco.mj_kinematics(m, d)
        return np.array([mujoco.mj_geomDistance(m, d, a, b, 10.0, None) for a, b in pairs])

    return -np.column_stack([(dist(q + EPS * e) - dist(q - EPS * e)) / (2 * EPS) for e in np.eye(m.nq)])


def _thrusters(m, q):
    return np.eye(m.nu)


V, F = JOINT_VELOCITY, JOINT_FORCE
# name, element, kind, variable, reference rows (model, q) -> (m, n_var), or a list of them per task term
ARM = [
    ("BodyVelocityTask", lambda: T.BodyVelocityTask("tip"), "task", V, _twist),
    ("BodyPositionTask", lambda: T.BodyPositionTask("tip"), "task", V, lambda m, q: _frame_jacobians(m, q)[0]),
    ("BodyOrientationTask", lambda: T.BodyOrientationTask("tip"), "task", V, lambda m, q: _frame_jacobians(m, q)[1]),
    ("BodyPoseTask", lambda: T.BodyPoseTask("tip"), "task", V, lambda m, q: list(_frame_jacobians(m, q))),
    ("BodyAccelerationTask", lambda: T.BodyAccelerationTask("tip"), "task", V, _twist),
    ("BodyForceTask", lambda: T.BodyForceTask("tip"), "task", F, _joints),
    ("JointPositionTask", lambda: T.JointPositionTask(), "task", V, _joints),
    ("JointVelocityTask", lambda: T.JointVelocityTask(), "task", V, _joints),
    ("JointAccelerationTask", lambda: T.JointAccelerationTask(), "task", V, _joints),
    ("JointForceTask", lambda: T.JointForceTask(), "task", F, _joints),
    ("GenericTask", lambda: T.GenericTask(lambda p, kin: (jnp.eye(3), -kin.q), rows=3), "task", V, _joints),
    ("JointPositionConstraint", lambda: C.JointPositionConstraint(), "constraint", V, _two_sided(_joints)),
    ("JointVelocityConstraint", lambda: C.JointVelocityConstraint(), "constraint", V, _two_sided(_joints)),
    (
        "JointBrakingConstraint",
        lambda: C.JointBrakingConstraint(max_deceleration=10.0, substeps=5),
        "constraint",
        V,
        _two_sided(_joints),
    ),
    ("JointAccelerationConstraint", lambda: C.JointAccelerationConstraint(), "constraint", V, _two_sided(_joints)),
    ("JointForceConstraint", lambda: C.JointForceConstraint(), "constraint", F, _two_sided(_joints)),
    ("BodyVelocityConstraint", lambda: C.BodyVelocityConstraint("tip"), "constraint", V, _two_sided(_twist)),
    # the forearm (geom 2) and the upright link1 (geom 0)
    (
        "CollisionAvoidanceConstraint",
        lambda: C.CollisionAvoidanceConstraint(("link3", "link1"), capsule_samples=0),
        "constraint",
        V,
        _distance_rows,
    ),
]
AUV = [
    ("VehicleForceTask", lambda: T.VehicleForceTask("hull"), "task", F, lambda m, q: _thruster_wrenches(m, q)),
    ("VehicleVelocityTask", lambda: T.VehicleVelocityTask("hull"), "task", F, lambda m, q: _thruster_wrenches(m, q)),
    ("VehiclePoseTask", lambda: T.VehiclePoseTask("hull"), "task", F, lambda m, q: _thruster_wrenches(m, q)),
    ("LeastThrustTask", lambda: T.LeastThrustTask(), "task", F, _thrusters),
    ("ThrustLimitConstraint", lambda: C.ThrustLimitConstraint(), "constraint", F, _two_sided(_thrusters)),
    ("ThrustRateConstraint", lambda: C.ThrustRateConstraint(max_rate=100.0), "constraint", F, _two_sided(_thrusters)),
]
CASES = [("arm3",) + c for c in ARM] + [("rov8",) + c for c in AUV]


def _build(robot, make, kind):
    if robot == "arm3":
        model = models.arm3()
        ctrl = qpjax.KinematicTreeController(model, dt=0.01, force_output=True)
        filler = T.JointVelocityTask()
    else:
        model = models.load("rov8")
        ctrl = qpjax.AUVController(model, vehicle="hull", dt=0.02)
        filler = T.LeastThrustTask()
    element = make()
    if kind == "task":
        ctrl.add_task("element", element, priority=0)
    else:
        ctrl.add_task("filler", filler, priority=0)
        ctrl.add_constraint("element", element)
    return model, ctrl.build()


def _state(model, robot, rng):
    q = model.qpos0.copy()
    if robot == "arm3":
        q = q + rng.uniform(-0.8, 0.8, model.nq)
    else:  # a tilted, yawed vehicle away from the origin
        q[:3] = rng.normal(size=3)
        axis = rng.normal(size=3)
        axis /= np.linalg.norm(axis)
        q[3:7] = np.concatenate([[np.cos(0.4)], np.sin(0.4) * axis])
    return q


def _element_rows(h, kind, n_constraints_before):
    """``[(A, b)]`` per task term, or ``[(G, h)]`` of the constraint."""
    if kind == "task":
        return [(t.A, t.b) for lv in h.levels for t in lv]
    t = h.inequalities[n_constraints_before]
    return [(t.G, t.h)]


@pytest.mark.parametrize("robot,name,make,kind,var,reference", CASES, ids=[c[1] for c in CASES])
def test_task_and_constraint_contract(robot, name, make, kind, var, reference):
    rng = np.random.default_rng(sum(map(ord, name)))
    model, c = _build(robot, make, kind)
    q = _state(model, robot, rng)
    data = c.make_data(jnp.asarray(q), jnp.asarray(rng.normal(size=model.nv) * 0.1))
    params = c.init_params()
    index = list(c.spec.constraints).index("element") if kind == "constraint" else 0
    traces = []

    def lowered(p, d):
        traces.append(1)
        return c.hierarchy(p, d)

    lowered = jax.jit(lowered)
    h = lowered(params, data)
    rows = _element_rows(h, kind, index)
    n = c.variables.n
    ref = reference(model, q)
    refs = ref if isinstance(ref, list) else [ref] * len(rows)
    assert len(refs) == len(rows)
    lo, width = c.variables.offset(var), (model.nv if robot == "arm3" else model.nu)
    for (M, v), R in zip(rows, refs):
        M, v = np.asarray(M), np.asarray(v)
        assert M.ndim == 2 and M.shape[1] == n and v.shape == (M.shape[0],), (M.shape, v.shape)
        assert np.all(np.isfinite(M))
        assert np.all(np.isfinite(v)) if kind == "task" else not np.any(np.isnan(v) | np.isneginf(v))
        assert M.shape[0] == R.shape[0], (name, M.shape, R.shape)
        block = M[:, lo : lo + width]
        assert np.allclose(np.delete(M, np.s_[lo : lo + width], axis=1), 0.0)  # no other variable
        for i in range(M.shape[0]):
            scale = block[i] @ R[i] / (R[i] @ R[i])
            assert abs(scale) > 1e-9, (name, i, block[i], R[i])
            np.testing.assert_allclose(block[i], scale * R[i], atol=1e-6 * np.abs(block[i]).max())

    # selection zeroes every row (BodyForceTask's selects wrench components: their
    # target becomes zero); active = 0 removes the element; one trace for all of it
    p = params["element"]
    if "selection" in p._fields:
        sel = params.copy()
        sel["element"] = p._replace(selection=jnp.zeros_like(p.selection))
        for M, v in _element_rows(lowered(sel, data), kind, index):
            assert np.allclose(v, 0.0)
            assert np.allclose(M, 0.0) or name == "BodyForceTask"
    off = params.copy()
    off["element"] = p._replace(active=jnp.zeros(()))
    for M, v in _element_rows(lowered(off, data), kind, index):
        assert np.allclose(M, 0.0)
        assert np.allclose(v, 0.0) if kind == "task" else np.all(np.isposinf(v))
    changed = params.copy()
    changed["element"] = jax.tree.map(lambda a: a * 1.5 + 0.1, p)._replace(active=p.active)
    lowered(changed, data)
    assert len(traces) == 1, f"{name}: changing params recompiled"


def test_every_exported_element_has_a_contract_case():
    """The contract above covers every task and constraint class that
    ``qpjax.tasks`` and ``qpjax.constraints`` export, found by walking them: a new
    element fails here, by name, until it has a case."""
    import inspect

    from qpjax import constraints, tasks

    found = {
        name
        for module, base in ((tasks, tasks.Task), (constraints, constraints.Constraint))
        for name in module.__all__
        if inspect.isclass(obj := getattr(module, name)) and issubclass(obj, base) and not inspect.isabstract(obj)
    }
    assert len(found) > 20
    assert not found - {c[1] for c in CASES}, f"no contract case for {sorted(found - {c[1] for c in CASES})}"


def test_every_element_class_is_exported():
    """Every public concrete task and constraint class defined in the package's
    modules (found through the bases' subclasses) is exported, so that the walk
    above finds it: defining the class is the only registration."""
    import importlib
    import inspect
    import pkgutil

    from qpjax import constraints, tasks

    def subclasses(cls):
        for sub in cls.__subclasses__():
            yield sub
            yield from subclasses(sub)

    missing = []
    for package, base in ((tasks, tasks.Task), (constraints, constraints.Constraint)):
        for info in pkgutil.iter_modules(package.__path__):
            importlib.import_module(f"{package.__name__}.{info.name}")
        for cls in set(subclasses(base)):
            public = not cls.__name__.startswith("_") and cls.__module__.startswith(package.__name__ + ".")
            if public and not inspect.isabstract(cls) and cls.__name__ not in package.__all__:
                missing.append(f"{cls.__module__}.{cls.__name__}")
    assert not missing, f"defined but not exported from qpjax.tasks / qpjax.constraints: {missing}"
