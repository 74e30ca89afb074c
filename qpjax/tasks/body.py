"""Body tasks: twists, poses, accelerations and wrenches of a body or site.

Conventions (docs/design.md §2): a twist is ``[v; ω]``; the Jacobian ``J (6, nc)`` maps
controlled joint velocities to the twist of the frame's origin relative to
``root`` (default world), expressed in the orientation of ``reference``
(default world). Position and orientation targets are expressed in the
reference frame; the orientation error is ``log(R* Rᵀ)`` (rotation vector) in
the reference frame. Position-like tasks become velocity targets through a
gain: ``v* = v_ff + K (x* − x)``. Choose a ``reference`` rigidly attached to
``root`` (the default: both the world) for the error and the twist to agree.
"""

from typing import NamedTuple

import jax
import jax.numpy as jnp
import mujoco
import numpy as np

from qpjax import rotation
from qpjax.context import BuildContext, State, body_jacobian
from qpjax.errors import ConfigurationError
from qpjax.params import params_type
from qpjax.tasks.base import Task, TaskTerm, selected
from qpjax.variables import JOINT_FORCE, JOINT_VELOCITY


@params_type
class BodyVelocityParams(NamedTuple):
    target: jax.Array  # (6,) twist [v; ω] in the reference frame
    weight: jax.Array
    selection: jax.Array  # (6,)
    active: jax.Array = 1.0  # 1: on; 0: the element contributes no rows (traced: switch it any tick)


@params_type
class BodyPositionParams(NamedTuple):
    target: jax.Array  # (3,) position in the reference frame
    feedforward: jax.Array  # (3,) linear velocity
    gain: jax.Array  # () or (3,), 1/s
    weight: jax.Array
    selection: jax.Array  # (3,)
    active: jax.Array = 1.0  # 1: on; 0: the element contributes no rows (traced: switch it any tick)


@params_type
class BodyOrientationParams(NamedTuple):
    target: jax.Array  # (4,) quaternion [w, x, y, z] in the reference frame
    feedforward: jax.Array  # (3,) angular velocity
    gain: jax.Array
    weight: jax.Array
    selection: jax.Array  # (3,)
    active: jax.Array = 1.0  # 1: on; 0: the element contributes no rows (traced: switch it any tick)
    quaternion_fields = ("target",)  # checked as rotations by the controller (not a field)


@params_type
class BodyPoseParams(NamedTuple):
    position_target: jax.Array  # (3,) target position in the reference frame
    orientation_target: jax.Array  # (4,) target quaternion [w, x, y, z] in the reference frame
    feedforward: jax.Array  # (6,) twist
    position_gain: jax.Array
    orientation_gain: jax.Array
    weight: jax.Array  # the task's weight; the subtasks' real weights are weight × local
    position_weight: jax.Array
    orientation_weight: jax.Array
    selection: jax.Array  # (6,)
    active: jax.Array = 1.0  # 1: on; 0: the element contributes no rows (traced: switch it any tick)
    quaternion_fields = ("orientation_target",)  # checked as rotations by the controller (not a field)


@params_type
class BodyAccelerationParams(NamedTuple):
    target: jax.Array  # (6,) spatial acceleration [a; α] in the reference frame
    weight: jax.Array
    selection: jax.Array
    active: jax.Array = 1.0  # 1: on; 0: the element contributes no rows (traced: switch it any tick)


@params_type
class BodyForceParams(NamedTuple):
    target: jax.Array  # (6,) wrench [f; τ] in the reference frame, applied by the body
    weight: jax.Array
    selection: jax.Array
    active: jax.Array = 1.0  # 1: on; 0: the element contributes no rows (traced: switch it any tick)


def _f(x):
    return np.asarray(x, np.float64)


class _BodyTask(Task):
    def __init__(self, frame: str, root: str = "world", reference: str = "world") -> None:
        self.frame, self.root, self.reference = frame, root, reference

    def bind(self, ctx: BuildContext) -> None:
        self._body = ctx.frame_index(self.frame)
        self._root = ctx.frame_index(self.root)
        self._ref = ctx.frame_index(self.reference)

    def jacobian(self, state: State) -> jax.Array:
        return body_jacobian(state, self._body, self._root, self._ref)

    def pose_in_reference(self, state: State) -> tuple[jax.Array, jax.Array]:
        k = state.kin
        R_ref = k.rot[self._ref]
        return R_ref.T @ (k.pos[self._body] - k.pos[self._ref]), R_ref.T @ k.rot[self._body]

    def _default_pose(self, ctx: BuildContext):
        """The frame's pose in the reference frame at the model's ``qpos0``."""
        m = ctx.model
        d = mujoco.MjData(m)
        mujoco.mj_kinematics(m, d)

        def pose(f):
            fr = ctx.frames[f]
            if fr.kind == "world":
                return np.zeros(3), np.eye(3)
            if fr.kind == "body":
                return d.xpos[fr.id].copy(), d.xmat[fr.id].reshape(3, 3).copy()
            return d.site_xpos[fr.id].copy(), d.site_xmat[fr.id].reshape(3, 3).copy()

        p, R = pose(self.frame)
        p_ref, R_ref = pose(self.reference)
        quat = np.zeros(4)
        mujoco.mju_mat2Quat(quat, (R_ref.T @ R).reshape(-1))
        return R_ref.T @ (p - p_ref), quat

    def _position_rows(self, state, J, target, ff, gain):
        p, _ = self.pose_in_reference(state)
        return J[:3], ff + gain * (target - p)

    def _orientation_rows(self, state, J, target, ff, gain):
        _, R = self.pose_in_reference(state)
        R_star = rotation.quaternion_to_matrix(target)
        return J[3:], ff + gain * rotation.log(R_star @ R.T)


class BodyVelocityTask(_BodyTask):
    """``‖S (J v − v*)‖²``: the frame moves with twist ``v* (6,)`` (reference frame)."""

    def default_params(self, ctx: BuildContext) -> BodyVelocityParams:
        return BodyVelocityParams(np.zeros(6), _f(1.0), np.ones(6))

    def terms(self, params: BodyVelocityParams, state: State) -> list[TaskTerm]:
        A, b = selected(self.jacobian(state), params.target, params.selection)
        return [TaskTerm(0, {JOINT_VELOCITY: A}, b, params.weight)]


class BodyPositionTask(_BodyTask):
    """``‖S (J_v v − v_ff − K (p* − p))‖²`` (3 rows)."""

    def default_params(self, ctx: BuildContext) -> BodyPositionParams:
        p, _ = self._default_pose(ctx)
        return BodyPositionParams(p, np.zeros(3), _f(10.0), _f(1.0), np.ones(3))

    def terms(self, params: BodyPositionParams, state: State) -> list[TaskTerm]:
        A, b = self._position_rows(state, self.jacobian(state), params.target, params.feedforward, params.gain)
        A, b = selected(A, b, params.selection)
        return [TaskTerm(0, {JOINT_VELOCITY: A}, b, params.weight)]


class BodyOrientationTask(_BodyTask):
    """``‖S (J_ω v − ω_ff − K log(R* Rᵀ))‖²`` (3 rows); target a quaternion ``[w,x,y,z]``."""

    def default_params(self, ctx: BuildContext) -> BodyOrientationParams:
        _, quat = self._default_pose(ctx)
        return BodyOrientationParams(quat, np.zeros(3), _f(10.0), _f(1.0), np.ones(3))

    def terms(self, params: BodyOrientationParams, state: State) -> list[TaskTerm]:
        A, b = self._orientation_rows(state, self.jacobian(state), params.target, params.feedforward, params.gain)
        A, b = selected(A, b, params.selection)
        return [TaskTerm(0, {JOINT_VELOCITY: A}, b, params.weight)]


class BodyPoseTask(_BodyTask):
    """Position and orientation as two subtasks, each with its own local priority
    (static, added to the task's) and local weight (traced, multiplied by the
    task's): ``BodyPoseTask("hand", orientation_priority=1)`` puts the
    orientation one level below the position."""

    def __init__(
        self,
        frame: str,
        root: str = "world",
        reference: str = "world",
        position_priority: int = 0,
        orientation_priority: int = 0,
    ) -> None:
        super().__init__(frame, root, reference)
        for name, v in (("position_priority", position_priority), ("orientation_priority", orientation_priority)):
            if not isinstance(v, int) or v < 0:
                raise ConfigurationError(f"{name} must be an int >= 0, got {v!r}")
        self.position_priority, self.orientation_priority = position_priority, orientation_priority

    def default_params(self, ctx: BuildContext) -> BodyPoseParams:
        p, quat = self._default_pose(ctx)
        return BodyPoseParams(p, quat, np.zeros(6), _f(10.0), _f(10.0), _f(1.0), _f(1.0), _f(1.0), np.ones(6))

    def terms(self, params: BodyPoseParams, state: State) -> list[TaskTerm]:
        J = self.jacobian(state)
        Ap, bp = self._position_rows(state, J, params.position_target, params.feedforward[:3], params.position_gain)
        Ao, bo = self._orientation_rows(
            state, J, params.orientation_target, params.feedforward[3:], params.orientation_gain
        )
        Ap, bp = selected(Ap, bp, params.selection[:3])
        Ao, bo = selected(Ao, bo, params.selection[3:])
        return [
            TaskTerm(self.position_priority, {JOINT_VELOCITY: Ap}, bp, params.weight * params.position_weight),
            TaskTerm(self.orientation_priority, {JOINT_VELOCITY: Ao}, bo, params.weight * params.orientation_weight),
        ]


class BodyAccelerationTask(_BodyTask):
    """``‖S (J (v − q̇)/dt − a*)‖²``: the spatial acceleration over the next period.
    The drift term ``J̇ q̇`` is neglected (it is second order in ``q̇``)."""

    def default_params(self, ctx: BuildContext) -> BodyAccelerationParams:
        return BodyAccelerationParams(np.zeros(6), _f(1.0), np.ones(6))

    def terms(self, params: BodyAccelerationParams, state: State) -> list[TaskTerm]:
        J = self.jacobian(state)
        A, b = selected(J / state.dt, params.target + J @ state.kin.qdot / state.dt, params.selection)
        return [TaskTerm(0, {JOINT_VELOCITY: A}, b, params.weight)]


class BodyForceTask(_BodyTask):
    """The joint forces that make the body apply the wrench ``F* (6,)`` (reference
    frame) quasi-statically: ``‖τ − Jᵀ S F*‖²`` on ``joint_force`` (``nc`` rows).
    Unselected wrench components are commanded as zero."""

    variables = (JOINT_FORCE,)

    def default_params(self, ctx: BuildContext) -> BodyForceParams:
        return BodyForceParams(np.zeros(6), _f(1.0), np.ones(6))

    def terms(self, params: BodyForceParams, state: State) -> list[TaskTerm]:
        J = self.jacobian(state)
        s = jnp.asarray(params.selection, J.dtype)
        nc = J.shape[1]
        return [TaskTerm(0, {JOINT_FORCE: jnp.eye(nc, dtype=J.dtype)}, J.T @ (s * params.target), params.weight)]
