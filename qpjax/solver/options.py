"""Solver options: static settings of a hierarchy solve.

:class:`SolverOptions` is a pytree with no leaves, so it can be passed to a
jitted function as an ordinary argument: changing it recompiles, changing any
array does not.
"""

import functools
import warnings
from dataclasses import dataclass, fields, replace
from typing import ClassVar, Literal

import jax
import jax.numpy as jnp

from qpjax.errors import ConfigurationError

Method = Literal["nullspace", "band"]


@jax.tree_util.register_static
@dataclass(frozen=True)
class SolverOptions:
    """How :func:`qpjax.solve_hierarchy` solves each level.

    Attributes:
        method: how a level keeps what the levels above achieved.
            ``"nullspace"`` (default): ``x = x*_{k-1} + P z`` with ``P`` the
            projector onto the null space of every higher least-squares
            row (and every equality), so the frozen rows never reach the QP
            solver; exact up to the rank tolerance. ``"band"``: the frozen rows
            as two-sided inequalities ``|A_j x - A_j x*| <= band``.
            ``benchmarks/freezing_methods.py`` compares them.
        iterations: interior-point iterations per level. With
            ``stop_tolerance=None`` (default) every problem runs exactly this many:
            fixed cost under ``vmap``, the mode for RL throughput. Otherwise the
            maximum.
        stop_tolerance: stop a level's solver when its KKT residual is below this
            (``max`` of the stationarity, primal residual and mean
            complementarity; qpax's own test cannot stop below about 1e-6).
            Under ``vmap`` every lane then runs until the slowest converges.
        regularization: ``ε`` added to the diagonal entries of a level's Hessian
            that are below it, so that every variable has a cost.
        proximal: ``ρ`` added to every diagonal entry of every level's Hessian, so
            that it is positive definite also where least-squares rows are
            rank-deficient and no bound covers the rest (the solver factors it
            by Cholesky). It biases a level's optimum by ``O(ρ/λ)``, ``λ`` the
            smallest curvature of its costs. ``None``: 1e-10 in float64, 1e-6 in
            float32. This is the one deviation from the seed's rule of
            regularizing small diagonal entries only.
        status_tolerance: relative residual (stationarity, feasibility,
            complementarity) under which a level counts as solved. ``None``:
            1e-5 in float64, 2e-3 in float32.
        cost_tolerance: a level also needs its duality gap (how far its cost
            can be above the optimum, the proximal's pull included) below
            ``cost_tolerance × (1 + cost)`` to count as solved: a residual that
            is small row by row can still leave a large cost error along a
            direction of little curvature. ``None``: 1e-5 in float64, 1e-3 in
            float32.
        rank_tolerance: singular values of the frozen rows below
            ``rank_tolerance × σ_max`` count as zero (``"nullspace"``).
            ``None``: 1e-7 in float64, 1e-3 in float32.
        band_width: half-width of the freezing band (``method="band"``). ``None``: 1e-6 in
            float64, 1e-3 in float32.
        gradient: how a level's implicit gradients are taken.
            ``"active_set"`` (default): exactly, at the solution, with the rows
            of dual above slack as equalities (every matrix of the size of the
            level's cost: right in float32 also with many active bounds).
            ``"relaxed"``: at the point relaxed to complementarity ``s z = κ``
            (``gradient_kappa``), smooth across active bounds; its weights
            ``z/s`` grow without bound as ``κ → 0``.
        gradient_kappa: ``κ`` of ``gradient="relaxed"`` (qpax's
            ``target_kappa``). ``None``: 1e-8 in float64, 1e-5 in float32.
        backend: the level QP solver. ``"ipm"`` (default): qpjax's own
            fixed-iteration predictor-corrector interior point, unrolled for small
            dense QPs (:mod:`qpjax.solver.ipm`; ``benchmarks/peers.py`` has the
            numbers). ``"pallas"``: the same interior point as one Pallas kernel
            over the batch (:mod:`qpjax.solver.pallas_ipm`: Triton on GPUs,
            interpret mode elsewhere), fixed iteration count only.
            ``"qpax"``: qpax's explicit backend, the reference (and the
            solver used for a level with both equalities and inequalities,
            which only the ``"band"`` method produces).
        freeze_active: (``"nullspace"``) a global inequality row strongly
            active at a solved level (multiplier above ``active_multiplier`` and
            above its slack) is held at its value for the interior point of
            the levels below: without it a saturated level leaves the level
            below a feasible set with no interior, which a float32 interior
            point cannot solve. A held row is a guess, not part of the
            problem: the active-set refinement releases it where the level
            below wants to leave it, and the level is certified with it as an
            inequality (:mod:`qpjax.solver.level`).
        active_multiplier: the multiplier (in the level's normalized cost units,
            rows of unit max-norm) above which a row counts as strongly active.

    The tolerances at a glance: ``stop_tolerance`` ends the interior point
    early (a speed setting); ``status_tolerance`` and ``cost_tolerance`` decide
    what counts as solved (the status); ``rank_tolerance`` decides which
    frozen rows are independent (the structure). Old names (``tolerance``,
    ``band``, ``active_tolerance``) are accepted with a ``DeprecationWarning``.
    """

    method: Method = "nullspace"
    iterations: int = 20
    stop_tolerance: float | None = None
    regularization: float = 1e-6
    proximal: float | None = None
    status_tolerance: float | None = None
    cost_tolerance: float | None = None
    rank_tolerance: float | None = None
    band_width: float | None = None
    gradient_kappa: float | None = None
    backend: Literal["ipm", "pallas", "qpax"] = "ipm"
    gradient: Literal["active_set", "relaxed"] = "active_set"
    freeze_active: bool = True
    active_multiplier: float = 1e-3

    def __post_init__(self):
        if self.method not in ("nullspace", "band"):
            raise ConfigurationError(f"method must be 'nullspace' or 'band', got {self.method!r}")
        if not isinstance(self.iterations, int) or self.iterations < 1:
            raise ConfigurationError(f"iterations must be a positive int, got {self.iterations!r}")
        if self.backend not in ("ipm", "pallas", "qpax"):
            raise ConfigurationError(f"backend must be 'ipm', 'pallas' or 'qpax', got {self.backend!r}")
        if self.backend == "pallas" and self.stop_tolerance is not None:
            raise ConfigurationError("backend='pallas' runs a fixed iteration count: leave stop_tolerance None")
        if self.gradient not in ("active_set", "relaxed"):
            raise ConfigurationError(f"gradient must be 'active_set' or 'relaxed', got {self.gradient!r}")
        for f in fields(self):
            v = getattr(self, f.name)
            if f.name in ("method", "iterations", "backend", "gradient", "freeze_active") or v is None:
                continue
            if not v > 0:
                raise ConfigurationError(f"{f.name} must be > 0, got {v!r}")

    # dtype-dependent defaults of the fields left None: (float64, float32)
    DEFAULTS: ClassVar[dict[str, tuple[float, float]]] = {
        "proximal": (1e-10, 1e-6),
        "status_tolerance": (1e-5, 2e-3),
        "cost_tolerance": (1e-5, 1e-3),
        "rank_tolerance": (1e-7, 1e-3),
        "band_width": (1e-6, 1e-3),
        "gradient_kappa": (1e-8, 1e-5),
    }

    def resolved(self, dtype: jnp.dtype | type) -> "SolverOptions":
        """These options with every field left None set to its default for
        ``dtype`` (:attr:`DEFAULTS`): what a solve of that dtype uses."""
        single = jnp.finfo(dtype).bits <= 32
        return replace(
            self,
            **{k: (f32 if single else f64) for k, (f64, f32) in self.DEFAULTS.items() if getattr(self, k) is None},
        )

    def __getattr__(self, name: str):
        if name in RENAMED:  # the deprecated field names, read
            warnings.warn(f"SolverOptions.{name} is now {RENAMED[name]}", DeprecationWarning, stacklevel=2)
            return getattr(self, RENAMED[name])
        raise AttributeError(f"{type(self).__name__!r} object has no attribute {name!r}")

    @property
    def kappa(self) -> float | None:
        """The gradient relaxation handed to the QP solver (None: the exact active-set gradient)."""
        return self.gradient_kappa if self.gradient == "relaxed" else None


RENAMED = {"tolerance": "stop_tolerance", "band": "band_width", "active_tolerance": "active_multiplier"}
_dataclass_init = SolverOptions.__init__


@functools.wraps(_dataclass_init)
def _init(self, *args, **changes):
    for old, new in RENAMED.items():
        if old in changes:
            warnings.warn(f"SolverOptions({old}=...) is now SolverOptions({new}=...)", DeprecationWarning, stacklevel=2)
            changes[new] = changes.pop(old)
    _dataclass_init(self, *args, **changes)


SolverOptions.__init__ = _init
