"""Thruster constraints of the AUV controller."""

from collections.abc import Sequence
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from jax.typing import ArrayLike

from qpjax.constraints.base import CommandLimits, Constraint, ConstraintRows
from qpjax.context import VehicleContext, VehicleState
from qpjax.errors import ModelError
from qpjax.params import params_type
from qpjax.variables import JOINT_FORCE


@params_type
class ThrustLimitParams(NamedTuple):
    lower: jax.Array  # (nt,)
    upper: jax.Array  # (nt,)
    active: jax.Array = 1.0  # 1: on; 0: the element contributes no rows (traced: switch it any tick)


@params_type
class ThrustRateParams(NamedTuple):
    maximum: jax.Array  # (nt,) per second
    active: jax.Array = 1.0  # 1: on; 0: the element contributes no rows (traced: switch it any tick)


class ThrustLimitConstraint(Constraint):
    """``f_min ≤ f ≤ f_max`` per thruster; defaults: the actuators' ``ctrlrange``
    (asymmetric forward/reverse limits welcome)."""

    variables = (JOINT_FORCE,)

    def bind(self, ctx: VehicleContext) -> None:
        m = ctx.model
        acts = np.asarray(ctx.actuators)
        if not np.all(m.actuator_ctrllimited[acts]):
            free = [ctx.thrusters[i] for i, a in enumerate(acts) if not m.actuator_ctrllimited[a]]
            raise ModelError(
                f"ThrustLimitConstraint: thrusters {', '.join(free)} have no ctrlrange; give them one in the model"
            )

    def default_params(self, ctx: VehicleContext) -> ThrustLimitParams:
        r = ctx.model.actuator_ctrlrange[np.asarray(ctx.actuators)]
        return ThrustLimitParams(r[:, 0].copy(), r[:, 1].copy())

    def rows(self, params: ThrustLimitParams, state: VehicleState) -> ConstraintRows:
        nt = state.kin.B.shape[1]
        eye = jnp.eye(nt, dtype=state.kin.B.dtype)
        return ConstraintRows(
            {JOINT_FORCE: jnp.concatenate([eye, -eye])}, jnp.concatenate([params.upper, -params.lower])
        )

    def command_limits(self, params: ThrustLimitParams, state: VehicleState) -> CommandLimits:
        return CommandLimits(JOINT_FORCE, np.arange(state.kin.B.shape[1]), params.lower, params.upper)


class ThrustRateConstraint(Constraint):
    """``|f − f_prev| ≤ dt r_max``. The previous thrust is the state's: the
    thrusters' current ``data.ctrl`` (the command applied last period), so the
    constraint needs nothing beyond ``mjx.Data``."""

    variables = (JOINT_FORCE,)

    def __init__(self, max_rate: ArrayLike | Sequence[float] = 200.0) -> None:
        self.max_rate = max_rate

    def default_params(self, ctx: VehicleContext) -> ThrustRateParams:
        return ThrustRateParams(np.asarray(self.max_rate, np.float64) * np.ones(ctx.nt))

    def rows(self, params: ThrustRateParams, state: VehicleState) -> ConstraintRows:
        nt = state.kin.B.shape[1]
        eye = jnp.eye(nt, dtype=state.kin.B.dtype)
        step = state.dt * params.maximum
        f0 = state.kin.f_prev
        return ConstraintRows({JOINT_FORCE: jnp.concatenate([eye, -eye])}, jnp.concatenate([step + f0, step - f0]))
