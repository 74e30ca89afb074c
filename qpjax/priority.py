"""Priorities and weights of tasks and their subtasks (the seed's rules).

A subtask never rises above its parent:

* :class:`Priority`: real = minimum + local, where a subtask's minimum is its
  parent's real priority (a top-level task's minimum is 0). Task A local 2
  with subtasks B (local 0) and C (local 1): A=2, B=2, C=3; set A to 0 and
  A=0, B=0, C=1.
* :class:`TaskWeight`: real = parent's real weight × local weight (a top-level
  task's parent weight is 1).

Priorities shape the hierarchy and are static (Python ints); weights are
traced data and may be arrays.
"""

from __future__ import annotations

from dataclasses import dataclass, field


@dataclass
class Priority:
    """Priority of a task: 0 is the highest; larger values are lower levels."""

    local: int = 0
    parent: Priority | None = field(default=None, repr=False)

    def __post_init__(self):
        if isinstance(self.local, bool) or not isinstance(self.local, int):
            raise TypeError(f"priority must be an int, got {self.local!r}")
        if self.local < 0:
            raise ValueError(f"priority must be >= 0 (0 is the highest), got {self.local}")

    @property
    def minimum(self) -> int:
        return 0 if self.parent is None else self.parent.real

    @property
    def real(self) -> int:
        return self.minimum + self.local

    def subtask(self, local: int = 0) -> Priority:
        """The priority of a subtask with this priority as its parent."""
        return Priority(local, parent=self)


@dataclass
class TaskWeight:
    """Weight of a task: multiplies its least-squares cost within its level."""

    local: float = 1.0
    parent: TaskWeight | None = field(default=None, repr=False)

    def __post_init__(self):
        try:
            negative = bool(self.local < 0)
        except Exception:  # traced or array-valued: checked where it is used
            negative = False
        if negative:
            raise ValueError(f"weight must be >= 0, got {self.local}")

    @property
    def real(self):
        return self.local if self.parent is None else self.parent.real * self.local

    def subtask(self, local: float = 1.0) -> TaskWeight:
        """The weight of a subtask with this weight as its parent."""
        return TaskWeight(local, parent=self)
