"""Joint constraints (docs/design.md §3), on all controlled joints or a subset.

Defaults come from the model; every limit is a traced param, and ``±inf``
means no limit (the row is dropped by :func:`qpjax.solve_hierarchy`):

* position: ``jnt_range`` of limited joints; a joint with ``limited="false"``
  (a continuous hinge) has none;
* velocity: the custom numeric ``velocity_limit`` (one value per hinge/slide
  joint of the model, in joint order), or ``max_velocity=`` given to the
  constraint; MJCF has no velocity-limit attribute of its own;
* force: the joint's ``actuatorfrcrange`` if set; else the sum over the
  actuators on the joint of ``gear × forcerange`` for an actuator with a
  ``forcerange``, or ``gear × gain × ctrlrange`` for a direct force actuator
  (``<motor>``: fixed gain, no bias, no dynamics); a position or velocity servo
  without ``forcerange`` (whose ``ctrlrange`` is an angle or a speed) gives no
  force limit.
"""

import warnings
from collections.abc import Sequence
from typing import NamedTuple

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
from jax.typing import ArrayLike

from qpjax.constraints.base import CommandLimits, Constraint, ConstraintRows
from qpjax.context import BuildContext, State
from qpjax.errors import ConfigurationError, ModelError
from qpjax.params import params_type
from qpjax.variables import JOINT_FORCE, JOINT_VELOCITY


@params_type
class JointBoundsParams(NamedTuple):
    """Two-sided bounds ``lower ≤ · ≤ upper`` per joint (positions, forces)."""

    lower: jax.Array  # (k,)
    upper: jax.Array  # (k,)
    active: jax.Array = 1.0  # 1: on; 0: the element contributes no rows (traced: switch it any tick)


@params_type
class JointMaximumParams(NamedTuple):
    """A symmetric bound ``|·| ≤ maximum`` per joint (velocities, accelerations)."""

    maximum: jax.Array  # (k,), symmetric: |·| <= maximum
    active: jax.Array = 1.0  # 1: on; 0: the element contributes no rows (traced: switch it any tick)


def _joint_ids(ctx: BuildContext, idx):
    names = [ctx.joints[i] for i in idx]
    return [mujoco.mj_name2id(ctx.model, mujoco.mjtObj.mjOBJ_JOINT, n) for n in names]


def model_position_limits(ctx: BuildContext, idx: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    m = ctx.model
    lo, hi = [], []
    for j in _joint_ids(ctx, idx):
        if m.jnt_limited[j]:
            lo.append(m.jnt_range[j, 0])
            hi.append(m.jnt_range[j, 1])
        else:
            lo.append(-np.inf)
            hi.append(np.inf)
    return np.asarray(lo), np.asarray(hi)


def joint_velocity_limits(m: mujoco.MjModel) -> dict[int, float] | None:
    """``{joint id: limit}`` of the hinge and slide joints from the model's custom
    numeric ``velocity_limit`` (one value per hinge/slide joint, in joint order);
    None without it."""
    nid = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_NUMERIC, "velocity_limit")
    if nid < 0:
        return None
    adr, size = m.numeric_adr[nid], m.numeric_size[nid]
    data = m.numeric_data[adr : adr + size]
    hinge_slide = [
        j
        for j in range(m.njnt)
        if m.jnt_type[j] in (int(mujoco.mjtJoint.mjJNT_HINGE), int(mujoco.mjtJoint.mjJNT_SLIDE))
    ]
    if size != len(hinge_slide):
        raise ModelError(
            f"custom numeric 'velocity_limit' has {size} values; the model has {len(hinge_slide)} hinge/slide joints"
        )
    return {j: float(v) for j, v in zip(hinge_slide, data)}


def model_velocity_limits(ctx: BuildContext, idx: np.ndarray) -> np.ndarray | None:
    limits = joint_velocity_limits(ctx.model)
    return None if limits is None else np.asarray([limits[j] for j in _joint_ids(ctx, idx)])


def _is_force_actuator(m: mujoco.MjModel, a: int) -> bool:
    """A direct force actuator (``<motor>``): force = gain × ctrl, no bias, no dynamics."""
    return (
        m.actuator_gaintype[a] == int(mujoco.mjtGain.mjGAIN_FIXED)
        and m.actuator_biastype[a] == int(mujoco.mjtBias.mjBIAS_NONE)
        and m.actuator_dyntype[a] == int(mujoco.mjtDyn.mjDYN_NONE)
    )


def actuator_force_range(m: mujoco.MjModel, a: int) -> tuple[float, float] | None:
    """``(lo, hi)`` of the joint force actuator ``a`` can apply, or None if unknown
    (module docstring)."""
    gear = m.actuator_gear[a, 0]
    if m.actuator_forcelimited[a]:
        r = gear * m.actuator_forcerange[a]
    elif m.actuator_ctrllimited[a] and _is_force_actuator(m, a):
        r = gear * m.actuator_gainprm[a, 0] * m.actuator_ctrlrange[a]
    else:
        return None
    return float(np.min(r)), float(np.max(r))


def model_force_limits(ctx: BuildContext, idx: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    m = ctx.model
    lo, hi = [], []
    for j in _joint_ids(ctx, idx):
        if m.jnt_actfrclimited[j]:
            lo.append(m.jnt_actfrcrange[j, 0])
            hi.append(m.jnt_actfrcrange[j, 1])
            continue
        acts = [
            a
            for a in range(m.nu)
            if m.actuator_trntype[a] == int(mujoco.mjtTrn.mjTRN_JOINT) and m.actuator_trnid[a, 0] == j
        ]
        ranges = [actuator_force_range(m, a) for a in acts]
        if not acts or any(r is None for r in ranges):
            lo.append(-np.inf)
            hi.append(np.inf)
            continue
        lo.append(sum(r[0] for r in ranges))
        hi.append(sum(r[1] for r in ranges))
    return np.asarray(lo), np.asarray(hi)


class _JointConstraint(Constraint):
    def __init__(self, joints: Sequence[str] | None = None) -> None:
        self.joints = None if joints is None else tuple(joints)

    def bind(self, ctx: BuildContext) -> None:
        self._idx = ctx.joint_subset(self.joints)
        self._E = np.eye(ctx.nc)[self._idx]

    def _box(self, var, upper_h, lower_h, dtype, scale=1.0):
        """Rows ``scale·E x ≤ upper_h`` and ``−scale·E x ≤ lower_h``."""
        E = jnp.asarray(self._E, dtype) * scale
        return ConstraintRows({var: jnp.concatenate([E, -E])}, jnp.concatenate([upper_h, lower_h]))


def _substeps(substeps) -> tuple[int, float]:
    """``(n, c)``: the physics substeps a command's torque is held over, and the
    share ``c = (n + 1) / (2 n)`` of the period's travel its velocity makes."""
    if isinstance(substeps, bool) or not isinstance(substeps, (int, np.integer)) or substeps < 1:
        raise ConfigurationError(f"substeps must be a positive integer, got {substeps!r}")
    n = int(substeps)
    return n, (n + 1) / (2 * n)


class JointPositionConstraint(_JointConstraint):
    """``q_min ≤ q + dt ((1 − c) q̇ + c v) ≤ q_max``: the position after the
    control period stays in range.

    ``c`` says how the commanded velocity ``v`` moves the joint over the period
    ``dt``. With ``substeps = 1`` (default) ``c = 1``: the joint moves at ``v``
    for the whole period (a velocity servo, or a torque integrated in one
    physics step), ``q + dt v``. A torque held over ``dt`` and integrated in
    ``n = substeps`` semi-implicit Euler steps of ``dt / n`` ramps the velocity
    from ``q̇`` to ``v`` (constant acceleration ``(v − q̇) / dt``), and the joint
    travels ``dt ((n − 1) q̇ + (n + 1) v) / (2 n)``: ``c = (n + 1) / (2 n)``,
    0.6 for MuJoCo's 5 steps of 2 ms in a 10 ms period. With ``c = 1`` there, a
    joint braking into its limit (``v < q̇``) ends the period
    ``(1 − c) dt (q̇ − v)`` past the bound the QP kept.

    Args:
        joints: the constrained joints (default: every controlled joint).
        substeps: physics steps per control period over which the command's
            torque is held (``force_output`` controllers driving MuJoCo's
            Euler integrator); 1 for a velocity command.
    """

    def __init__(self, joints: Sequence[str] | None = None, substeps: int = 1) -> None:
        super().__init__(joints)
        self.substeps, self.velocity_share = _substeps(substeps)

    def default_params(self, ctx: BuildContext) -> JointBoundsParams:
        return JointBoundsParams(*model_position_limits(ctx, self._idx))

    def rows(self, params: JointBoundsParams, state: State) -> ConstraintRows:
        q = state.kin.q[self._idx]
        if self.substeps == 1:
            return self._box(JOINT_VELOCITY, params.upper - q, q - params.lower, q.dtype, state.dt)
        c = self.velocity_share
        drift = (1.0 - c) * state.dt * state.kin.qdot[self._idx]  # travel that v cannot change
        return self._box(JOINT_VELOCITY, params.upper - q - drift, q - params.lower + drift, q.dtype, c * state.dt)


@params_type
class JointBrakingParams(NamedTuple):
    """The range ``lower ≤ q ≤ upper`` a joint must be able to stop in, and the
    deceleration it can count on to stop."""

    lower: jax.Array  # (k,)
    upper: jax.Array  # (k,)
    max_deceleration: jax.Array  # (k,), > 0; inf: no braking bound
    active: jax.Array = 1.0  # 1: on; 0: the element contributes no rows (traced: switch it any tick)


class JointBrakingConstraint(_JointConstraint):
    """The joint can still stop inside its range: at the period's end, braking at
    ``a = max_deceleration`` from the commanded velocity ``v`` stops it before
    ``q_max`` (and ``q_min``).

    With the position after the period ``q' = q + dt ((1 − c) q̇ + c v)``
    (:class:`JointPositionConstraint`, ``c = (n + 1) / (2 n)`` for ``n =
    substeps``) and the stopping distance ``v² / (2 a)``, ``q' + v² / (2 a) ≤
    q_max`` is, for ``v ≥ 0``::

        v ≤ −a c dt + √((a c dt)² + 2 a G),   G = max(q_max − q − (1 − c) dt q̇, 0)

    a bound on ``v`` that the state fixes (mirrored at ``q_min``). A position
    bound alone looks one period ahead: a joint that arrives near its limit
    faster than its torque can stop it in one period has no feasible command
    left. With this bound it slows down in time: where the previous command
    kept it, braking at ``a`` stays feasible (the discrete stopping distance is
    below ``v² / (2 a)`` for ``c ≥ 1/2``). ``a`` must be a deceleration the
    torque limits give in every configuration near the limit; inf turns the
    bound off.

    Args:
        joints: the constrained joints (default: every controlled joint).
        max_deceleration: ``a`` (rad/s² or m/s²), a scalar or one per joint.
        substeps: as in :class:`JointPositionConstraint`.
    """

    def __init__(
        self,
        joints: Sequence[str] | None = None,
        max_deceleration: ArrayLike | Sequence[float] = 10.0,
        substeps: int = 1,
    ) -> None:
        super().__init__(joints)
        a = np.asarray(max_deceleration, np.float64)
        if np.any(~(a > 0)):
            raise ConfigurationError(f"max_deceleration must be > 0 (inf: off), got {max_deceleration!r}")
        self.max_deceleration = a
        self.substeps, self.velocity_share = _substeps(substeps)

    def default_params(self, ctx: BuildContext) -> JointBrakingParams:
        k = len(self._idx)
        return JointBrakingParams(*model_position_limits(ctx, self._idx), self.max_deceleration * np.ones(k))

    def rows(self, params: JointBrakingParams, state: State) -> ConstraintRows:
        q, qd = state.kin.q[self._idx], state.kin.qdot[self._idx]
        c = self.velocity_share
        drift = (1.0 - c) * state.dt * qd
        a = jnp.asarray(params.max_deceleration, q.dtype)
        finite = jnp.isfinite(a)
        a = jnp.where(finite, a, 1.0)
        acdt = a * c * state.dt

        def fastest(room):  # the largest speed from which the joint stops within `room`
            v = -acdt + jnp.sqrt(acdt**2 + 2.0 * a * jnp.maximum(room, 0.0))
            return jnp.where(finite, v, jnp.inf)

        upper = fastest(params.upper - q - drift)
        lower = fastest(q - params.lower + drift)
        return self._box(JOINT_VELOCITY, upper, lower, q.dtype)


class JointVelocityConstraint(_JointConstraint):
    """``|v| ≤ v_max``. Default from the model's custom numeric ``velocity_limit``,
    or ``max_velocity`` given here."""

    def __init__(
        self, joints: Sequence[str] | None = None, max_velocity: ArrayLike | Sequence[float] | None = None
    ) -> None:
        super().__init__(joints)
        self.max_velocity = max_velocity

    def default_params(self, ctx: BuildContext) -> JointMaximumParams:
        k = len(self._idx)
        if self.max_velocity is not None:
            return JointMaximumParams(np.asarray(self.max_velocity, np.float64) * np.ones(k))
        v = model_velocity_limits(ctx, self._idx)
        if v is None:
            raise ModelError(
                "JointVelocityConstraint: the model has no velocity limits (custom numeric "
                "'velocity_limit'); pass max_velocity="
            )
        return JointMaximumParams(v)

    def rows(self, params: JointMaximumParams, state: State) -> ConstraintRows:
        return self._box(JOINT_VELOCITY, params.maximum, params.maximum, state.kin.q.dtype)

    def command_limits(self, params: JointMaximumParams, state: State) -> CommandLimits:
        return CommandLimits(JOINT_VELOCITY, self._idx, -params.maximum, params.maximum)


class JointAccelerationConstraint(_JointConstraint):
    """``|v − q̇| ≤ dt a_max``."""

    def __init__(
        self, joints: Sequence[str] | None = None, max_acceleration: ArrayLike | Sequence[float] = 10.0
    ) -> None:
        super().__init__(joints)
        self.max_acceleration = max_acceleration

    def default_params(self, ctx: BuildContext) -> JointMaximumParams:
        return JointMaximumParams(np.asarray(self.max_acceleration, np.float64) * np.ones(len(self._idx)))

    def rows(self, params: JointMaximumParams, state: State) -> ConstraintRows:
        qd = state.kin.qdot[self._idx]
        da = state.dt * params.maximum
        return self._box(JOINT_VELOCITY, da + qd, da - qd, qd.dtype)


class JointForceConstraint(_JointConstraint):
    """``τ_min ≤ τ + b ≤ τ_max``: room is left for the bias forces ``b`` that the
    controller or the robot adds (docs/design.md §3). Added automatically on every
    controlled joint when ``joint_force`` exists (as ``"joint_force_limits"``),
    unless one is given."""

    variables = (JOINT_FORCE,)

    def default_params(self, ctx: BuildContext) -> JointBoundsParams:
        return JointBoundsParams(*model_force_limits(ctx, self._idx))

    def rows(self, params: JointBoundsParams, state: State) -> ConstraintRows:
        b = state.kin.bias[self._idx]
        return self._box(JOINT_FORCE, params.upper - b, b - params.lower, b.dtype)

    def command_limits(self, params: JointBoundsParams, state: State) -> CommandLimits:
        return CommandLimits(JOINT_FORCE, self._idx, params.lower, params.upper, state.kin.bias[self._idx])


_RENAMED = {"JointRangeParams": "JointBoundsParams", "JointLimitParams": "JointMaximumParams"}


def __getattr__(name):
    if name in _RENAMED:
        warnings.warn(f"{name} is now {_RENAMED[name]}", DeprecationWarning, stacklevel=2)
        return globals()[_RENAMED[name]]
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
