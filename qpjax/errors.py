"""The errors qpjax raises, all :class:`QpjaxError` (a ``ValueError``).

* :class:`ConfigurationError`: a task, constraint, option or param that is not
  valid (a name, a range, a negative weight, a missing task), with the valid
  choices listed.
* :class:`ModelError`: the MuJoCo model lacks what was asked of it (a body,
  joint, site actuator or limit), with the model's valid names listed.
* :class:`ShapeError`: an array of the wrong shape or structure.
* :class:`ArgumentTypeError`: an argument of the wrong type (also a ``TypeError``).
* :class:`UsageError`: a call out of order: a built controller changed, an
  environment stepped before its reset (also a ``RuntimeError``).

Nothing else is raised on purpose: ``tests/test_errors.py`` reads every
``raise`` of ``qpjax/`` and ``envs/``.
"""


class QpjaxError(ValueError):
    """Base class of qpjax's input errors."""


class ConfigurationError(QpjaxError):
    """A task, constraint, option or param that is not valid."""


class ModelError(QpjaxError):
    """The MuJoCo model lacks a body, joint, actuator or limit that was asked for."""


class ShapeError(QpjaxError):
    """An array of the wrong shape or pytree structure."""


class ArgumentTypeError(QpjaxError, TypeError):
    """An argument of the wrong type (a ``MjData`` where an ``mjx.Data`` goes)."""


class UsageError(QpjaxError, RuntimeError):
    """A call out of order: a built controller changed, a step before a reset."""
