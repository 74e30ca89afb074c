"""The solver stack: terms, options and status, one QP (:mod:`~qpjax.solver.qp`
over the interior point :mod:`~qpjax.solver.ipm`), the null-space projector
(:mod:`~qpjax.solver.nullspace`) and the hierarchy of levels
(:mod:`~qpjax.solver.hierarchy`), with the small linear algebra they share
(:mod:`~qpjax.solver.linalg`). It imports nothing from the robot side
(kinematics, tasks, constraints, controllers)."""

from qpjax.solver.hierarchy import HierarchySolution, level_costs, levels_by_priority, solve_hierarchy
from qpjax.solver.options import SolverOptions
from qpjax.solver.status import Status
from qpjax.solver.terms import Equality, Inequality, LeastSquares, Linear

__all__ = [
    "Equality",
    "HierarchySolution",
    "Inequality",
    "LeastSquares",
    "Linear",
    "SolverOptions",
    "Status",
    "level_costs",
    "levels_by_priority",
    "solve_hierarchy",
]
