"""What a constraint is: static configuration that lowers, given traced params
(limits) and the state, to inequality rows ``Σ_var G_var x_var ≤ h`` that hold on
every level. A limit of ``±inf`` (no limit) gives ``h = +inf``, a row that
:func:`qpjax.solve_hierarchy` drops."""

import abc
from typing import Any, NamedTuple

import jax

from qpjax.context import BuildContext, State
from qpjax.variables import JOINT_VELOCITY


class ConstraintRows(NamedTuple):
    """``Σ_var G_var x_var ≤ h``: ``blocks`` maps a variable name to ``G (p, n_var)``."""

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


class Constraint(abc.ABC):
    """The contract of a hard constraint (subclass it to add one); it holds on
    every level.

    * :attr:`variables`: the controller variables its rows act on.
    * :meth:`bind` (at ``add_constraint``): resolve names against the model,
      raise early naming the valid choices.
    * :meth:`default_params`: its traced params (limits, margins, gains), a
      ``NamedTuple`` with at least ``active`` (``0`` drops its rows without a
      recompile); ``add_constraint`` checks the field.
    * :meth:`rows`: the inequality rows at a state (:class:`ConstraintRows`),
      pure and traceable, ``p`` static; ``h = +inf`` for no limit.
    * :meth:`command_limits` (optional): the physical limit the rows stand
      for, which the controller checks on the command in its own units.

    ``tests/test_contract.py`` finds every subclass exported by
    :mod:`qpjax.constraints` and needs a case for it (it fails, naming the
    class, for a public subclass not exported or without a case).
    """

    variables: tuple[str, ...] = (JOINT_VELOCITY,)

    def bind(self, ctx: BuildContext) -> None:  # noqa: B027  (a hook)
        """Resolve names against ``ctx.model``; raise early on bad input. Default: nothing to resolve."""

    @abc.abstractmethod
    def default_params(self, ctx: BuildContext) -> NamedTuple:
        """The params at build time: a ``NamedTuple`` with an ``active`` field."""

    @abc.abstractmethod
    def rows(self, params: Any, state: State) -> ConstraintRows:
        """``Σ_var G_var x_var ≤ h`` at ``state``: ``G_var (p, n_var)``, ``h (p,)``."""

    def command_limits(self, params: Any, state: State) -> CommandLimits | None:
        """The physical limit the rows stand for, checked on the command in its own
        units (:class:`CommandLimits`); None where the rows are no such box."""
        return None

    def __repr__(self):
        fields = ", ".join(f"{k}={v!r}" for k, v in vars(self).items() if not k.startswith("_"))
        return f"{type(self).__name__}({fields})"
