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


class Constraint:
    variables: tuple[str, ...] = (JOINT_VELOCITY,)

    def bind(self, ctx: BuildContext) -> None:
        """Resolve names against the model; raise early on bad input."""

    def default_params(self, ctx: BuildContext) -> NamedTuple:
        raise NotImplementedError

    def rows(self, params: Any, state: State) -> ConstraintRows:
        raise NotImplementedError

    def __repr__(self):
        fields = ", ".join(f"{k}={v!r}" for k, v in vars(self).items() if not k.startswith("_"))
        return f"{type(self).__name__}({fields})"
