"""The errors qpjax raises for bad input, all caught by ``except ValueError``.

* :class:`ConfigurationError`: a task, constraint, option or param that is not
  valid (a name, a range, a missing task), with the valid choices listed.
* :class:`ModelError`: the MuJoCo model lacks what was asked of it (a body,
  joint, site actuator or limit), with the model's valid names listed.
* :class:`ShapeError`: an array of the wrong shape or structure.
"""


class QpjaxError(ValueError):
    """Base class of qpjax's input errors."""


class ConfigurationError(QpjaxError):
    """A task, constraint, option or param that is not valid."""


class ModelError(QpjaxError):
    """The MuJoCo model lacks a body, joint, actuator or limit that was asked for."""


class ShapeError(QpjaxError):
    """An array of the wrong shape or pytree structure."""
