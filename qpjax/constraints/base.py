"""What a constraint is: static configuration that lowers, given traced params
(limits) and the state, to inequality rows ``Σ_var G_var x_var ≤ h`` that hold on
every level. A limit of ``±inf`` (no limit) gives ``h = +inf``, a row that
:func:`qpjax.solve_hierarchy` drops."""

from typing import Any, NamedTuple

import jax

from qpjax.context import BuildContext, State
from qpjax.variables import JOINT_VELOCITY


class ConstraintRows(NamedTuple):
    blocks: dict  # variable name -> G (p, nc)
    h: jax.Array  # (p,)


class CommandLimits(NamedTuple):
    """A physical limit that a constraint stands for, on the command in its own
    units: ``lower ≤ value[idx] + offset ≤ upper`` for the command's ``variable``
    (``offset``: e.g. the bias force that a joint force limit leaves room for).
    The controller checks it on the command to ``1e-3`` of the limit in float32
    (``1e-6`` in float64): a command beyond it is never ``SOLUTION_FOUND``."""

    variable: str
    idx: Any  # static index array into the variable's block
    lower: jax.Array
    upper: jax.Array
    offset: Any = 0.0


class Constraint:
    variables: tuple[str, ...] = (JOINT_VELOCITY,)

    def bind(self, ctx: BuildContext) -> None:
        """Resolve names against the model; raise early on bad input."""

    def default_params(self, ctx: BuildContext) -> NamedTuple:
        raise NotImplementedError

    def rows(self, params: Any, state: State) -> ConstraintRows:
        raise NotImplementedError

    def command_limits(self, params: Any, state: State) -> CommandLimits | None:
        """The physical limit the rows stand for, checked on the command in its own
        units (:class:`CommandLimits`); None where the rows are no such box."""
        return None

    def __repr__(self):
        fields = ", ".join(f"{k}={v!r}" for k, v in vars(self).items() if not k.startswith("_"))
        return f"{type(self).__name__}({fields})"
