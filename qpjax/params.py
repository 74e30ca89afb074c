"""Params of tasks and constraints: NamedTuples of arrays (pytrees), one per
element, with the field names as their vocabulary (``target``, ``gain``,
``weight``, ``selection``; ``position_target``, ``position_gain``… where a task
has parts)."""

import warnings

from qpjax.errors import ConfigurationError


def params_type(cls):
    """Class decorator for a params NamedTuple: ``_replace`` with a field the
    class does not have raises :class:`~qpjax.errors.ConfigurationError` listing
    the valid fields (plain NamedTuples name only the unexpected one).

    A class attribute ``renamed_fields = {"old": "new"}`` keeps old field names
    working, with a ``DeprecationWarning``: in ``_replace`` and as attributes."""
    replace = cls._replace
    renamed = dict(getattr(cls, "renamed_fields", {}))

    def _renamed(old):
        new = renamed[old]
        warnings.warn(f"{cls.__name__}.{old} is now {cls.__name__}.{new}", DeprecationWarning, stacklevel=3)
        return new

    def _replace(self, **changes):
        changes = {(_renamed(k) if k in renamed else k): v for k, v in changes.items()}
        unknown = sorted(set(changes) - set(cls._fields))
        if unknown:
            raise ConfigurationError(
                f"{cls.__name__} has no field {', '.join(map(repr, unknown))}; its fields: {', '.join(cls._fields)}"
            )
        return replace(self, **changes)

    _replace.__doc__ = replace.__doc__
    cls._replace = _replace
    for old in renamed:
        setattr(
            cls, old, property(lambda self, old=old: getattr(self, _renamed(old)), doc=f"Deprecated: {renamed[old]}.")
        )
    return cls
