"""Controllers: a builder (static tasks, constraints, priorities) that returns a
pure ``solve(params, data) -> command``."""

from qpjax.controllers.auv import AUVCommand, AUVController, BuiltAUVController
from qpjax.controllers.kinematic_tree import BuiltKinematicTreeController, KinematicTreeCommand, KinematicTreeController

__all__ = [
    "AUVCommand",
    "AUVController",
    "BuiltAUVController",
    "BuiltKinematicTreeController",
    "KinematicTreeCommand",
    "KinematicTreeController",
]
