"""Params of tasks and constraints: NamedTuples of arrays (pytrees), one per
element, with the field names as their vocabulary (``target``, ``gain``,
``weight``, ``selection``; ``position_target``, ``position_gain``… where a task
has parts)."""

from qpjax.errors import ConfigurationError


def params_type(cls):
    """Class decorator for a params NamedTuple: ``_replace`` with a field the
    class does not have raises :class:`~qpjax.errors.ConfigurationError` listing
    the valid fields (plain NamedTuples name only the unexpected one)."""
    replace = cls._replace

    def _replace(self, **changes):
        unknown = sorted(set(changes) - set(cls._fields))
        if unknown:
            raise ConfigurationError(
                f"{cls.__name__} has no field {', '.join(map(repr, unknown))}; its fields: {', '.join(cls._fields)}"
            )
        return replace(self, **changes)

    _replace.__doc__ = replace.__doc__
    cls._replace = _replace
    return cls
