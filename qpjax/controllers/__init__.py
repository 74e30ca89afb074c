"""Controllers: a builder (static tasks, constraints, priorities) whose
``build()`` returns what users keep, a controller with the pure
``solve(params, data) -> command`` (its classes, ``Built…``, are not part of
the names to import)."""

from qpjax.controllers.auv import AUVCommand, AUVController
from qpjax.controllers.kinematic_tree import KinematicTreeCommand, KinematicTreeController

__all__ = [
    "AUVCommand",
    "AUVController",
    "KinematicTreeCommand",
    "KinematicTreeController",
]
