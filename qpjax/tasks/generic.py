"""A task from a user function."""

from collections.abc import Callable
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from qpjax.context import BuildContext, State
from qpjax.errors import ConfigurationError, ShapeError
from qpjax.params import params_type
from qpjax.tasks.base import Task, TaskTerm, selected
from qpjax.variables import JOINT_VELOCITY, ORDER


@params_type
class GenericParams(NamedTuple):
    user: Any  # the pytree handed to the user function
    weight: jax.Array
    selection: jax.Array  # (rows,)
    active: jax.Array = 1.0  # 1: on; 0: the element contributes no rows (traced: switch it any tick)


class GenericTask(Task):
    """``‖S (A x_var − b)‖²`` with ``(A (rows, nc), b (rows,)) = fn(user_params, kin)``.

    Args:
        fn: pure function of the user params pytree and :class:`qpjax.kinematics.Kinematics`.
        rows: number of rows it returns (static).
        variable: ``"joint_velocity"`` or ``"joint_force"``.
        params: default user params pytree (traced).
    """

    def __init__(self, fn: Callable, rows: int, variable: str = JOINT_VELOCITY, params: Any = ()) -> None:
        if variable not in ORDER:
            raise ConfigurationError(f"variable must be one of {ORDER}, got {variable!r}")
        if not isinstance(rows, int) or rows < 1:
            raise ConfigurationError(f"rows must be a positive int, got {rows!r}")
        self.fn, self.rows, self.variable, self.params = fn, rows, variable, params
        self.variables = (variable,)

    def default_params(self, ctx: BuildContext) -> GenericParams:
        return GenericParams(self.params, np.asarray(1.0), np.ones(self.rows))

    def terms(self, params: GenericParams, state: State) -> list[TaskTerm]:
        A, b = self.fn(params.user, state.kin)
        nc = state.kin.q.shape[0]
        if jnp.shape(A) != (self.rows, nc) or jnp.shape(b) != (self.rows,):
            raise ShapeError(
                f"GenericTask function returned A {jnp.shape(A)}, b {jnp.shape(b)}; "
                f"expected ({self.rows}, {nc}) and ({self.rows},)"
            )
        A, b = selected(A, b, params.selection)
        return [TaskTerm(0, {self.variable: A}, b, params.weight)]
