"""What a task is: static configuration that lowers, given traced params and the
robot's state, to weighted least-squares rows on the controller's variables.

A task lowers to one or more :class:`TaskTerm`\\ s (one per subtask); each is
``weight · ‖S (Σ_var A_var x_var − b)‖²`` with ``S`` the 0/1 row selection, at
priority ``task priority + local_priority`` (``local_priority ≥ 0``: a subtask
never rises above its parent). Targets, gains, weights and selections are
traced params; which frame, root, reference and joints are static.
"""

from typing import Any, NamedTuple

import jax
import jax.numpy as jnp

from qpjax.context import BuildContext, State
from qpjax.variables import JOINT_VELOCITY


class TaskTerm(NamedTuple):
    """Rows of one (sub)task: ``blocks`` maps a variable name to ``A (m, nc)``."""

    local_priority: int
    blocks: dict
    b: jax.Array
    weight: jax.Array


class Task:
    """Base class. Subclasses set :attr:`variables` and implement :meth:`bind`,
    :meth:`default_params` and :meth:`terms`."""

    variables: tuple[str, ...] = (JOINT_VELOCITY,)

    def bind(self, ctx: BuildContext) -> None:
        """Resolve names against the model; raise early on bad input."""

    def default_params(self, ctx: BuildContext) -> NamedTuple:
        raise NotImplementedError

    def terms(self, params: Any, state: State) -> list[TaskTerm]:
        raise NotImplementedError

    def __repr__(self):
        fields = ", ".join(f"{k}={v!r}" for k, v in vars(self).items() if not k.startswith("_"))
        return f"{type(self).__name__}({fields})"


def selected(A, b, selection):
    """Apply a 0/1 row selection: unselected rows become zero rows."""
    s = jnp.asarray(selection, b.dtype)
    return A * s[:, None], b * s
