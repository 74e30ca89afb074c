"""Joint tasks, on all controlled joints or a subset (``joints=[names]``).

Rows ``k`` = size of the subset; ``E (k, nc)`` picks the subset from the
controlled joints. Position-like tasks use a gain: ``v* = v_ff + K (q* − q)``.
"""

from collections.abc import Sequence
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from qpjax.context import BuildContext, State
from qpjax.params import params_type
from qpjax.tasks.base import Task, TaskTerm, selected
from qpjax.variables import JOINT_FORCE, JOINT_VELOCITY


@params_type
class JointPositionParams(NamedTuple):
    target: jax.Array  # (k,)
    feedforward: jax.Array  # (k,)
    gain: jax.Array  # () or (k,), 1/s
    weight: jax.Array
    selection: jax.Array  # (k,)
    active: jax.Array = 1.0  # 1: on; 0: the element contributes no rows (traced: switch it any tick)


@params_type
class JointTargetParams(NamedTuple):
    target: jax.Array  # (k,) velocity, acceleration or force
    weight: jax.Array
    selection: jax.Array  # (k,)
    active: jax.Array = 1.0  # 1: on; 0: the element contributes no rows (traced: switch it any tick)


class _JointTask(Task):
    def __init__(self, joints: Sequence[str] | None = None) -> None:
        self.joints = None if joints is None else tuple(joints)

    def bind(self, ctx: BuildContext) -> None:
        self._idx = ctx.joint_subset(self.joints)
        self._E = np.eye(ctx.nc)[self._idx]

    def _target_params(self, target):
        k = len(self._idx)
        return JointTargetParams(np.asarray(target, np.float64) * np.ones(k), np.asarray(1.0), np.ones(k))


class JointPositionTask(_JointTask):
    """``‖S (E v − v_ff − K (q* − E q))‖²``. Default target: the model's ``qpos0``
    (use ``init_params`` overrides for a keyframe)."""

    def default_params(self, ctx: BuildContext) -> JointPositionParams:
        q0 = np.asarray(ctx.model.qpos0)[np.asarray(ctx.qpos_idx)][self._idx]
        k = len(self._idx)
        return JointPositionParams(q0, np.zeros(k), np.asarray(10.0), np.asarray(1.0), np.ones(k))

    def terms(self, params: JointPositionParams, state: State) -> list[TaskTerm]:
        E = jnp.asarray(self._E, state.kin.q.dtype)
        b = params.feedforward + params.gain * (params.target - E @ state.kin.q)
        A, b = selected(E, b, params.selection)
        return [TaskTerm(0, {JOINT_VELOCITY: A}, b, params.weight)]


class JointVelocityTask(_JointTask):
    """``‖S (E v − v*)‖²``."""

    def default_params(self, ctx: BuildContext) -> JointTargetParams:
        return self._target_params(0.0)

    def terms(self, params: JointTargetParams, state: State) -> list[TaskTerm]:
        A, b = selected(jnp.asarray(self._E, state.kin.q.dtype), params.target, params.selection)
        return [TaskTerm(0, {JOINT_VELOCITY: A}, b, params.weight)]


class JointAccelerationTask(_JointTask):
    """``‖S (E (v − q̇)/dt − a*)‖²``: joint accelerations over the next period."""

    def default_params(self, ctx: BuildContext) -> JointTargetParams:
        return self._target_params(0.0)

    def terms(self, params: JointTargetParams, state: State) -> list[TaskTerm]:
        E = jnp.asarray(self._E, state.kin.q.dtype)
        A, b = selected(E / state.dt, params.target + E @ state.kin.qdot / state.dt, params.selection)
        return [TaskTerm(0, {JOINT_VELOCITY: A}, b, params.weight)]


class JointForceTask(_JointTask):
    """``‖S (E τ − τ*)‖²`` on ``joint_force`` (bias excluded, docs/design.md §3)."""

    variables = (JOINT_FORCE,)

    def default_params(self, ctx: BuildContext) -> JointTargetParams:
        return self._target_params(0.0)

    def terms(self, params: JointTargetParams, state: State) -> list[TaskTerm]:
        A, b = selected(jnp.asarray(self._E, state.kin.q.dtype), params.target, params.selection)
        return [TaskTerm(0, {JOINT_FORCE: A}, b, params.weight)]
