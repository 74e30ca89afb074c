"""Vehicle tasks of the AUV controller: wrenches made by thrusters (docs/design.md §4).

The variable is ``joint_force`` ``f``, one command per thruster. ``B (6, nt)`` is
the actuation matrix in the vehicle body frame (:class:`qpjax.kinematics.
VehicleKinematics`); in a reference frame with rotation ``R`` (body to
reference) it is ``blockdiag(R, R) B``, and a task's selection ``S`` picks rows
of that wrench. These are the AUV controller's tasks; it refuses the arm's
``Body*`` tasks, naming the vehicle task to use instead.
"""

from typing import NamedTuple

import jax
import jax.numpy as jnp
import mujoco
import numpy as np

from qpjax import rotation
from qpjax.context import VehicleContext, VehicleState
from qpjax.errors import ModelError
from qpjax.params import params_type
from qpjax.tasks.base import Task, TaskTerm, selected
from qpjax.variables import JOINT_FORCE


@params_type
class VehicleForceParams(NamedTuple):
    target: jax.Array  # (6,) wrench [f; τ] in the reference frame
    weight: jax.Array
    selection: jax.Array  # (6,)
    active: jax.Array = 1.0  # 1: on; 0: the element contributes no rows (traced: switch it any tick)


@params_type
class VehicleVelocityParams(NamedTuple):
    target: jax.Array  # (6,) twist [v; ω] in the reference frame
    damping: jax.Array  # (6,) K_d, wrench per unit velocity error (N·s/m, N·m·s/rad); default 2 M
    linear_drag: jax.Array  # (6,) drag feed-forward D₁ v*
    quadratic_drag: jax.Array  # (6,) drag feed-forward D₂ |v*| v*
    weight: jax.Array
    selection: jax.Array  # (6,)
    active: jax.Array = 1.0  # 1: on; 0: the element contributes no rows (traced: switch it any tick)
    renamed_fields = {"gain": "damping", "linear_damping": "linear_drag", "quadratic_damping": "quadratic_drag"}


@params_type
class VehiclePoseParams(NamedTuple):
    position_target: jax.Array  # (3,) target position, world
    orientation_target: jax.Array  # (4,) target quaternion [w, x, y, z], world
    stiffness: jax.Array  # (6,) K_p; default M ω² (ω = 2 rad/s) from the vehicle's mass and inertia
    damping: jax.Array  # (6,) K_d; default 2 M ω (critical damping)
    feedforward: jax.Array  # (6,) wrench added to the PD's, reference frame
    weight: jax.Array
    selection: jax.Array  # (6,)
    active: jax.Array = 1.0  # 1: on; 0: the element contributes no rows (traced: switch it any tick)
    quaternion_fields = ("orientation_target",)  # checked as rotations by the controller (not a field)


@params_type
class LeastThrustParams(NamedTuple):
    weight: jax.Array
    active: jax.Array = 1.0  # 1: on; 0: the element contributes no rows (traced: switch it any tick)


def _rigid_body_gains(ctx, omega: float, zeta: float = 1.0):
    """Per-axis PD gains from the vehicle's mass and inertia: natural frequency
    ``omega`` (rad/s) and damping ratio ``zeta`` on every axis, i.e.
    ``K_p = M ω²``, ``K_d = 2 ζ M ω`` with ``M = diag(m, m, m, I_x, I_y, I_z)``."""
    m = ctx.model
    mass = float(m.body_subtreemass[ctx.body])
    inertia = np.asarray(m.body_inertia[ctx.body], np.float64)
    M = np.concatenate([np.full(3, mass), inertia])
    return M * omega**2, 2 * zeta * M * omega


def _block_rotate(R, M):
    """``blockdiag(R, R) M`` for ``M (6, k)`` or ``(6,)``."""
    return jnp.concatenate([R @ M[:3], R @ M[3:]], axis=0)


class _VehicleTask(Task):
    variables = (JOINT_FORCE,)

    def __init__(self, body: str, reference: str = "world") -> None:
        self.body, self.reference = body, reference

    def bind(self, ctx: VehicleContext) -> None:
        name = _body_name(ctx)
        if self.body != name:
            raise ModelError(f"{type(self).__name__} must target the vehicle body {name!r}, got {self.body!r}")
        self._body, self._ref = ctx.frame_index(self.body), ctx.frame_index(self.reference)

    def body_to_reference(self, state: VehicleState) -> jax.Array:
        k = state.kin
        return k.rot[self._ref].T @ k.rot[self._body]

    def actuation(self, state: VehicleState) -> jax.Array:
        """``(6, nt)`` actuation matrix in the reference frame."""
        return _block_rotate(self.body_to_reference(state), state.kin.B)

    def twist_in_reference(self, state: VehicleState) -> jax.Array:
        return _block_rotate(state.kin.rot[self._ref].T, state.kin.twist)


def _body_name(ctx):
    return mujoco.mj_id2name(ctx.model, mujoco.mjtObj.mjOBJ_BODY, ctx.body)


class VehicleForceTask(_VehicleTask):
    """``‖S (B_ref f − F*)‖²``: the thrusters make the wrench ``F*``."""

    def default_params(self, ctx: VehicleContext) -> VehicleForceParams:
        return VehicleForceParams(np.zeros(6), np.asarray(1.0), np.ones(6))

    def terms(self, params: VehicleForceParams, state: VehicleState) -> list[TaskTerm]:
        A, b = selected(self.actuation(state), params.target, params.selection)
        return [TaskTerm(0, {JOINT_FORCE: A}, b, params.weight)]


class VehicleVelocityTask(_VehicleTask):
    """Velocity through a damping to a wrench: ``F* = K_d (v* − v) + D₁ v* + D₂ |v*| v*``,
    all in the reference frame (e.g. ``reference="hull"`` for surge and yaw).
    ``K_d`` (``damping``) is a wrench per velocity, not the 1/s gain of the arm's
    body tasks; ``D₁``, ``D₂`` (``linear_drag``, ``quadratic_drag``) feed the
    hull's drag forward."""

    def default_params(self, ctx: VehicleContext) -> VehicleVelocityParams:
        """Damping: ``2 M`` per axis (a first-order response of time constant 0.5 s)."""
        _, kd = _rigid_body_gains(ctx, omega=1.0)
        return VehicleVelocityParams(np.zeros(6), kd, np.zeros(6), np.zeros(6), np.asarray(1.0), np.ones(6))

    def terms(self, params: VehicleVelocityParams, state: VehicleState) -> list[TaskTerm]:
        v = self.twist_in_reference(state)
        t = params.target
        F = params.damping * (t - v) + params.linear_drag * t + params.quadratic_drag * jnp.abs(t) * t
        A, b = selected(self.actuation(state), F, params.selection)
        return [TaskTerm(0, {JOINT_FORCE: A}, b, params.weight)]


class VehiclePoseTask(_VehicleTask):
    """Pose through a PD to a wrench: ``F* = K_p [p* − p; log(R* Rᵀ)] − K_d [v; ω] + F_ff``,
    errors and twist in the world, the wrench rows read in the reference frame."""

    def default_params(self, ctx: VehicleContext) -> VehiclePoseParams:
        d = mujoco.MjData(ctx.model)
        mujoco.mj_kinematics(ctx.model, d)
        quat = np.zeros(4)
        mujoco.mju_mat2Quat(quat, d.xmat[ctx.body])
        kp, kd = _rigid_body_gains(ctx, omega=2.0)  # critically damped, 2 rad/s on every axis
        return VehiclePoseParams(d.xpos[ctx.body].copy(), quat, kp, kd, np.zeros(6), np.asarray(1.0), np.ones(6))

    def terms(self, params: VehiclePoseParams, state: VehicleState) -> list[TaskTerm]:
        k = state.kin
        rot_error = rotation.log(rotation.quaternion_to_matrix(params.orientation_target) @ k.rot[self._body].T)
        e = jnp.concatenate([params.position_target - k.pos[self._body], rot_error])
        F_world = params.stiffness * e - params.damping * k.twist
        F = _block_rotate(k.rot[self._ref].T, F_world) + params.feedforward
        A, b = selected(self.actuation(state), F, params.selection)
        return [TaskTerm(0, {JOINT_FORCE: A}, b, params.weight)]


class LeastThrustTask(Task):
    """``‖f‖²``: the least thrust, for the lowest level."""

    variables = (JOINT_FORCE,)

    def default_params(self, ctx: VehicleContext) -> LeastThrustParams:
        return LeastThrustParams(np.asarray(1.0))

    def terms(self, params: LeastThrustParams, state: VehicleState) -> list[TaskTerm]:
        nt = state.kin.B.shape[1]
        dtype = state.kin.B.dtype
        return [TaskTerm(0, {JOINT_FORCE: jnp.eye(nt, dtype=dtype)}, jnp.zeros(nt, dtype), params.weight)]
