"""qpjax: batched, jit-compiled, differentiable mixed-priority QP control.

The functional core is :func:`solve_hierarchy` over :class:`LeastSquares`,
:class:`Linear`, :class:`Inequality` and :class:`Equality` terms.
"""

from qpjax._startup import enable_compilation_cache as _enable_compilation_cache
from qpjax._startup import ensure_cpu_flags as _ensure_cpu_flags
from qpjax._startup import ensure_headless_gl as _ensure_headless_gl
from qpjax._startup import import_mjx_quietly as _import_mjx_quietly

_ensure_cpu_flags()  # before jax initialises its backends
_ensure_headless_gl()  # before mujoco is imported
_import_mjx_quietly()
_enable_compilation_cache()

from qpjax import constraints, distance, errors, models, rotation, sharding, tasks  # noqa: E402
from qpjax.controllers import AUVCommand, AUVController, KinematicTreeCommand, KinematicTreeController  # noqa: E402
from qpjax.errors import QpjaxError  # noqa: E402
from qpjax.solver import (  # noqa: E402
    Equality,
    HierarchySolution,
    Inequality,
    LeastSquares,
    Linear,
    SolverOptions,
    Status,
    level_costs,
    levels_by_priority,
    solve_hierarchy,
)

__all__ = [
    "AUVCommand",
    "AUVController",
    "KinematicTreeCommand",
    "KinematicTreeController",
    "constraints",
    "distance",
    "errors",
    "models",
    "rotation",
    "sharding",
    "tasks",
    "Equality",
    "HierarchySolution",
    "Inequality",
    "LeastSquares",
    "QpjaxError",
    "Linear",
    "SolverOptions",
    "Status",
    "level_costs",
    "levels_by_priority",
    "solve_hierarchy",
]
__version__ = "0.1.0"
