"""Reference scenarios: the shipped robots' controllers and batches of inputs that the
demo, the benchmarks and the docs share, each defined once.

* :func:`panda_controller`: the Panda under a TCP pose task and a posture, with
  joint position and velocity limits, in the forms (``form``)

  - ``"1L"``: pose and posture weighted on one level (what a single weighted QP,
    mink's, expresses);
  - ``"2L"``: pose (level 0) over posture (level 1), the reference problem;
  - ``"3L"``: position (0) over orientation (1) over posture (2);
  - ``"2L-torque"``: ``"2L"`` with joint-force variables, dynamics consistency and
    torque limits (the command carries ``joint_velocity`` and ``joint_force``).

* :func:`panda_states`, :func:`panda_inputs`: a batch of joint configurations near the
  home keyframe and reachable TCP targets (the TCP pose at other configurations near
  home, by C MuJoCo's forward kinematics); as arrays, or as ``(params, data)`` with
  the posture target at home.
* :func:`arm3_scene_controller`: the 3-joint arm among obstacles
  (``arm3_scene``): tip position (level 0) over posture (level 1), joint
  position and velocity limits, and collision avoidance of the forearm and the
  upper arm with the ball, the block, the pedestal and (the forearm) link1.
* :func:`rov_controller`, :func:`rov_inputs`: the 8-thruster ROV's allocation,
  attitude (depth, roll, pitch, level 0) over body velocity (level 1), thrust limits.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import mujoco
import numpy as np

from qpjax import constraints, models, tasks
from qpjax.controllers import AUVController, KinematicTreeController
from qpjax.controllers.auv import BuiltAUVController
from qpjax.controllers.kinematic_tree import BuiltKinematicTreeController
from qpjax.errors import ConfigurationError
from qpjax.solver import SolverOptions

PANDA_FORMS = ("1L", "2L", "3L", "2L-torque")


def panda_controller(
    form: str = "2L", *, dt: float = 0.01, iterations: int = 20, backend: str = "ipm", model=None
) -> tuple[mujoco.MjModel, BuiltKinematicTreeController]:
    """``(model, built controller)`` of the Panda in one of :data:`PANDA_FORMS`.

    Args:
        form: the hierarchy (module docstring).
        dt: control period (s): velocity limits become bounds on ``q̇``, position
            limits on ``q + q̇ dt``.
        iterations: interior-point iterations a level.
        backend: the level solver (``"ipm"``, ``"pallas"`` or ``"qpax"``).
        model: the ``MjModel`` (default ``models.panda()``).
    """
    if form not in PANDA_FORMS:
        raise ConfigurationError(f"form must be one of {list(PANDA_FORMS)}, got {form!r}")
    model = models.panda() if model is None else model
    torque = form == "2L-torque"
    ctrl = KinematicTreeController(
        model, dt=dt, force_output=torque, options=SolverOptions(iterations=iterations, backend=backend)
    )
    if form == "3L":
        ctrl.add_task("reach", tasks.BodyPoseTask("tcp", position_priority=0, orientation_priority=1), priority=0)
        ctrl.add_task("posture", tasks.JointPositionTask(), priority=2, weight=0.1)
    else:
        ctrl.add_task("reach", tasks.BodyPoseTask("tcp"), priority=0)
        ctrl.add_task("posture", tasks.JointPositionTask(), priority=0 if form == "1L" else 1, weight=0.1)
    ctrl.add_constraint("position", constraints.JointPositionConstraint())
    ctrl.add_constraint("velocity", constraints.JointVelocityConstraint())
    if torque:
        ctrl.add_constraint("torque", constraints.JointForceConstraint())
    return model, ctrl.build()


# the geom pairs the arm3 scene keeps apart: forearm and upper arm against the obstacles,
# the forearm against link1 (link2 and link3, parent and child, are MuJoCo-filtered)
ARM3_SCENE_PAIRS = (
    ("link3", ("ball", "block", "pedestal", "link1")),
    ("link2", ("ball", "block", "pedestal")),
)


def arm3_scene_controller(
    *, dt: float = 0.01, collision: bool = True, model=None
) -> tuple[mujoco.MjModel, BuiltKinematicTreeController]:
    """``(model, built controller)`` of the 3-joint arm in ``arm3_scene``: tip
    position (``"reach"``, level 0, gain 10/s) over posture (``"posture"``, level
    1, weight 0.01), ``"range"`` and ``"velocity"`` joint limits, and with
    ``collision`` a :class:`~qpjax.constraints.CollisionAvoidanceConstraint`
    (``"collision"``) over :data:`ARM3_SCENE_PAIRS` at its defaults."""
    model = models.load("arm3_scene") if model is None else model
    ctrl = KinematicTreeController(model, dt=dt)
    ctrl.add_task("reach", tasks.BodyPositionTask("tip"), priority=0)
    ctrl.add_task("posture", tasks.JointPositionTask(), priority=1, weight=1e-2)
    ctrl.add_constraint("velocity", constraints.JointVelocityConstraint())
    ctrl.add_constraint("range", constraints.JointPositionConstraint())
    if collision:
        ctrl.add_constraint("collision", constraints.CollisionAvoidanceConstraint(ARM3_SCENE_PAIRS))
    return model, ctrl.build()


def reachable_poses(model: mujoco.MjModel, configurations: np.ndarray, site: str = "tcp"):
    """``(positions (B, 3), quaternions (B, 4))`` of ``site`` at each configuration
    (C MuJoCo's ``mj_kinematics``)."""
    d = mujoco.MjData(model)
    sid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SITE, site)
    pos, quat = np.zeros((len(configurations), 3)), np.zeros((len(configurations), 4))
    for i, q in enumerate(configurations):
        d.qpos[:] = q
        mujoco.mj_kinematics(model, d)
        pos[i] = d.site_xpos[sid]
        mujoco.mju_mat2Quat(quat[i], d.site_xmat[sid])
    return pos, quat


def panda_states(model: mujoco.MjModel, batch: int, *, seed: int = 0, spread: float = 0.3, distinct_targets: int = 256):
    """``(q (B, nq), target positions (B, 3), target quaternions (B, 4))``: joint
    configurations ``home + U(−spread, spread)`` per joint and, for each, the TCP pose
    at another such configuration (:func:`reachable_poses`). Beyond
    ``distinct_targets`` the targets repeat (forward kinematics in Python is not what
    a benchmark times)."""
    home = model.key_qpos[0]
    rng = np.random.default_rng(seed)
    q = home + rng.uniform(-spread, spread, size=(batch, model.nq))
    qt = home + rng.uniform(-spread, spread, size=(min(batch, distinct_targets), model.nq))
    pos, quat = reachable_poses(model, qt)
    idx = np.arange(batch) % len(qt)
    return q, pos[idx], quat[idx]


def panda_inputs(
    controller: BuiltKinematicTreeController,
    batch: int,
    *,
    seed: int = 0,
    spread: float = 0.3,
    start_at_home: bool = False,
    dtype=jnp.float32,
    distinct_targets: int = 256,
):
    """``(params, data)`` with a leading batch axis for a :func:`panda_controller`:
    the states and targets of :func:`panda_states` (every arm at ``home`` with
    ``start_at_home``), the posture target at ``home``."""
    model = controller.model
    home = model.key_qpos[0]
    q, pos, quat = panda_states(model, batch, seed=seed, spread=spread, distinct_targets=distinct_targets)
    if start_at_home:
        q = np.broadcast_to(home, (batch, model.nq))
    params = jax.tree.map(lambda a: jnp.broadcast_to(a, (batch,) + a.shape), controller.init_params(dtype))
    params["reach"] = params["reach"]._replace(
        position_target=jnp.asarray(pos, dtype), orientation_target=jnp.asarray(quat, dtype)
    )
    params["posture"] = params["posture"]._replace(target=jnp.broadcast_to(jnp.asarray(home, dtype), (batch, model.nq)))
    data = jax.vmap(controller.make_data)(jnp.asarray(q, dtype))
    return params, data


def rov_controller(
    *, dt: float = 0.02, iterations: int = 20, backend: str = "ipm"
) -> tuple[mujoco.MjModel, BuiltAUVController]:
    """``(model, built controller)``: the shipped 8-thruster ROV (``models.load("rov8")``),
    ``VehiclePoseTask("hull")`` at level 0 (selected to depth, roll and pitch by
    :func:`rov_inputs`), ``VehicleVelocityTask`` in the hull frame at level 1, thrust limits;
    ``backend`` the level solver (:class:`qpjax.SolverOptions`)."""
    model = models.load("rov8")
    ctrl = AUVController(model, vehicle="hull", dt=dt, options=SolverOptions(iterations=iterations, backend=backend))
    ctrl.add_task("attitude", tasks.VehiclePoseTask("hull"), priority=0)
    ctrl.add_task("motion", tasks.VehicleVelocityTask("hull", reference="hull"), priority=1)
    ctrl.add_constraint("limits", constraints.ThrustLimitConstraint())
    return model, ctrl.build()


def rov_inputs(controller: BuiltAUVController, batch: int, *, seed: int = 0):
    """``(params, data)`` for :func:`rov_controller`: random hull positions (unit normal)
    and attitudes (small roll and pitch), the attitude task selected to depth, roll and
    pitch, body-velocity targets ``N(0, 1)``."""
    rng = np.random.default_rng(seed)
    quat = rng.normal(size=(batch, 4)) * np.array([1, 0.1, 0.1, 1])
    quat /= np.linalg.norm(quat, axis=1, keepdims=True)
    qpos = np.concatenate([rng.normal(size=(batch, 3)), quat], axis=1)
    data = jax.vmap(controller.make_data)(jnp.asarray(qpos, jnp.float32))
    p = jax.tree.map(lambda a: jnp.broadcast_to(a, (batch,) + a.shape), controller.init_params())
    p["attitude"] = p["attitude"]._replace(selection=jnp.broadcast_to(jnp.array([0, 0, 1, 1, 1, 0.0]), (batch, 6)))
    p["motion"] = p["motion"]._replace(target=jnp.asarray(rng.normal(size=(batch, 6)), jnp.float32))
    return p, data
