"""What a task is: static configuration that lowers, given traced params and the
robot's state, to weighted least-squares rows on the controller's variables.

A task lowers to one or more :class:`TaskTerm`\\ s (one per subtask); each is
``weight · ‖S (Σ_var A_var x_var − b)‖²`` with ``S`` the 0/1 row selection, at
priority ``task priority + local_priority`` (``local_priority ≥ 0``: a subtask
never rises above its parent). Targets, gains, weights and selections are
traced params; which frame, root, reference and joints are static.
"""

import abc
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


class Task(abc.ABC):
    """The contract of a task (subclass it to add one).

    * :attr:`variables`: the controller variables its rows act on (a controller
      refuses a task whose variables it does not have).
    * :meth:`bind` (at ``add_task``): resolve names (bodies, sites, joints)
      against the model and raise a :class:`qpjax.errors.ModelError` or
      :class:`~qpjax.errors.ConfigurationError` naming the valid choices.
    * :meth:`default_params`: its traced params, a ``NamedTuple`` of arrays (use
      :func:`qpjax.params.params_type`) with at least ``weight`` (scalar or per
      row, ``≥ 0``) and ``active`` (``0 … 1``, default 1: ``0`` removes the
      task's rows without a recompile); ``add_task`` checks both fields.
    * :meth:`terms`: given params and state, the least-squares rows
      (:class:`TaskTerm`), pure and traceable, shapes static.

    ``tests/test_contract.py`` finds every subclass exported by
    :mod:`qpjax.tasks` and checks it against finite differences and C MuJoCo;
    a new task is exported from :mod:`qpjax.tasks` and needs a case there (the
    test fails, naming the class, for a public subclass not exported or
    without a case).
    """

    variables: tuple[str, ...] = (JOINT_VELOCITY,)

    def bind(self, ctx: BuildContext) -> None:  # noqa: B027  (a hook: most tasks resolve names here)
        """Resolve names against ``ctx.model``; raise early on bad input. Default: nothing to resolve."""

    @abc.abstractmethod
    def default_params(self, ctx: BuildContext) -> NamedTuple:
        """The params at build time: a ``NamedTuple`` with ``weight`` and ``active``
        fields (targets at the model's ``qpos0``, gains in their documented units)."""

    @abc.abstractmethod
    def terms(self, params: Any, state: State) -> list[TaskTerm]:
        """The task's rows at ``state``: each :class:`TaskTerm` is
        ``weight · ‖Σ_var A_var x_var − b‖²`` with ``A_var (m, n_var)``, ``b (m,)``,
        ``m`` static; ``local_priority ≥ 0`` puts a subtask below the task's level."""

    def __repr__(self):
        fields = ", ".join(f"{k}={v!r}" for k, v in vars(self).items() if not k.startswith("_"))
        return f"{type(self).__name__}({fields})"


def selected(A: jax.Array, b: jax.Array, selection: jax.Array) -> tuple[jax.Array, jax.Array]:
    """Apply a 0/1 row selection: unselected rows become zero rows."""
    s = jnp.asarray(selection, b.dtype)
    return A * s[:, None], b * s
