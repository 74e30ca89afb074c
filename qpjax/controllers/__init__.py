"""Controllers: a builder (static tasks, constraints, priorities) that returns a
pure ``solve(params, data) -> command``."""

from qpjax.controllers.kinematic_tree import (BuiltKinematicTreeController, KinematicTreeCommand,
                                              KinematicTreeController)

__all__ = ["BuiltKinematicTreeController", "KinematicTreeCommand", "KinematicTreeController"]
