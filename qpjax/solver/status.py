"""Per-environment result of a hierarchy solve (the seed's ``ControllerResult``)."""

import enum


class Status(enum.IntEnum):
    """``SOLUTION_FOUND``: every level solved. ``PARTIAL_SOLUTION_FOUND``: at least
    the top level solved; the command is the last solved level's. ``NO_SOLUTION``:
    the top level failed; the command is the safe fallback."""

    SOLUTION_FOUND = 0
    PARTIAL_SOLUTION_FOUND = 1
    NO_SOLUTION = 2
