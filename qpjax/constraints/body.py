"""Body constraints."""

from collections.abc import Sequence
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from jax.typing import ArrayLike

from qpjax.constraints.base import Constraint, ConstraintRows
from qpjax.context import BuildContext, State, body_jacobian
from qpjax.errors import ShapeError
from qpjax.params import params_type
from qpjax.variables import JOINT_VELOCITY


@params_type
class BodyVelocityLimitParams(NamedTuple):
    maximum: jax.Array  # (6,) |twist| bound, in the reference frame
    active: jax.Array = 1.0  # 1: on; 0: the element contributes no rows (traced: switch it any tick)


class BodyVelocityConstraint(Constraint):
    """``−v_max ≤ Rᵀ_ref J v ≤ v_max``: the frame's world twist, read in the
    reference orientation, stays in a box given in that frame."""

    def __init__(
        self,
        frame: str,
        reference: str = "world",
        max_velocity: ArrayLike | Sequence[float] = (1.0, 1.0, 1.0, 3.0, 3.0, 3.0),
    ) -> None:
        self.frame, self.reference, self.max_velocity = frame, reference, max_velocity

    def bind(self, ctx: BuildContext) -> None:
        self._body, self._world, self._ref = (
            ctx.frame_index(self.frame),
            ctx.frame_index("world"),
            ctx.frame_index(self.reference),
        )
        if np.shape(self.max_velocity) not in ((), (6,)):
            raise ShapeError(f"max_velocity must be a scalar or (6,), got shape {np.shape(self.max_velocity)}")

    def default_params(self, ctx: BuildContext) -> BodyVelocityLimitParams:
        return BodyVelocityLimitParams(np.asarray(self.max_velocity, np.float64) * np.ones(6))

    def rows(self, params: BodyVelocityLimitParams, state: State) -> ConstraintRows:
        J = body_jacobian(state, self._body, self._world, self._ref)
        return ConstraintRows(
            {JOINT_VELOCITY: jnp.concatenate([J, -J])}, jnp.concatenate([params.maximum, params.maximum])
        )
