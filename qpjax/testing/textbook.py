"""A float64 reference for the textbook strict-priority QP hierarchy.

A hierarchy is ``levels`` (highest priority first; each a list of terms) plus global
``inequalities`` ``G x ≤ h`` and ``equalities`` ``C x = d`` that hold on every level.
Level ``k``, given the point ``x̂`` handed to it by level ``k − 1``, solves

    minimize    f_k(x) = Σ_{LeastSquares (A, b, w) of level k} Σ_i w_i (A_i x − b_i)²
                         + Σ_{Linear c of level k} cᵀ x
    subject to  G x ≤ h,  C x = d                        (global),
                level k's own Inequality and Equality terms,
                A_j x = A_j x̂   for every LeastSquares term (A_j, b_j) of every level j < k
                                (all of its rows, whatever their weight).

No inequality row is frozen or made an equality, and nothing regularises the value. Rows
with ``h_i = +inf`` are dropped. Because ``x̂`` meets the global inequalities only to the
tolerance of the solver that produced it, each global row is relaxed to
``h_i ← max(h_i, G_i x̂)``; the level's own rows are not. The reference quantity is the
optimal value ``f_k*``, which is unique even where the minimiser is not.

Method: the equalities are eliminated by an SVD null-space basis, ``x = x_p + N y``
(singular values below ``rank_rtol`` times the largest count as zero; equalities whose
least-squares residual exceeds ``EQ_RTOL`` per row make the level infeasible). The reduced
QP in ``y`` is solved by an interior-point method (Clarabel), a dual active-set method
(quadprog, Goldfarb–Idnani) and a primal–dual active-set method (DAQP); an active-set solver
that finds the rows inconsistent (a one-point set, empty by rounding) is retried with the rows
relaxed by each of ``SOLVE_SLACKS`` in turn. The unconstrained minimiser and the projected
handed point are candidates too. Every candidate that meets each inequality row within
``FEAS_RTOL · (1 + |h_i| + |G_i| |x|)`` is kept, and the one of lowest ``f_k`` is returned:
any feasible point bounds ``f_k*`` from above, so the minimum over candidates is never worse
than its best solver, even on feasible sets without interior (where an interior-point method
may stop early). No feasible candidate: infeasible.
"""

from collections.abc import Callable, Sequence
from typing import NamedTuple

import clarabel
import daqp
import numpy as np
import quadprog
from numpy.typing import ArrayLike
from scipy import sparse

from qpjax.errors import ConfigurationError, ShapeError
from qpjax.solver.terms import Equality, Inequality, LeastSquares, Linear

Term = LeastSquares | Linear | Inequality | Equality
Level = Sequence[Term]
QPSolve = Callable[[np.ndarray, np.ndarray, np.ndarray, np.ndarray], np.ndarray | None]

FEAS_RTOL = 1e-7  # per inequality row, relative to 1 + |h_i| + |G_i| |x|
EQ_RTOL = 1e-6  # per equality row: the handed point meets global equalities only to a solver's tolerance
# rows relaxed by these in turn (relative, as FEAS_RTOL) for an active-set solver that finds the exact rows
# inconsistent: a one-point set can be empty by rounding
SOLVE_SLACKS = (1e-13, 1e-12, 1e-11, 1e-10, 1e-9)
IPM_TOL = 1e-10  # Clarabel gap and feasibility tolerances
DAQP_PRIMAL_TOL = 1e-12  # DAQP's default (1e-6) accepts violations that the lowest-cost choice would reward
HESSIAN_SHIFT = 1e-12  # relative diagonal shift that makes the Hessian definite, for quadprog only


class LevelOptimum(NamedTuple):
    """The optimum of one level: ``x`` ``(n,)``, ``cost`` ``f_k(x)``, and whether the level is feasible."""

    x: np.ndarray
    cost: float
    feasible: bool


def _f64(a: ArrayLike) -> np.ndarray:
    return np.asarray(a, np.float64)


def _rows(M: ArrayLike, n: int) -> np.ndarray:
    return _f64(M).reshape(-1, n)


def _weights(term: LeastSquares, m: int) -> np.ndarray:
    return np.broadcast_to(_f64(1.0 if term.weight is None else term.weight), (m,))


def level_cost(level: Level, x: ArrayLike) -> float:
    """``f_k(x)`` in float64 for one level's terms (constraint terms are ignored)."""
    x = _f64(x)
    cost = 0.0
    for t in level:
        if isinstance(t, LeastSquares):
            r = _rows(t.A, x.size) @ x - _f64(t.b)
            cost += float(_weights(t, r.size) @ r**2)
        elif isinstance(t, Linear):
            cost += float(_f64(t.c) @ x)
    return cost


def _dimension(terms: Sequence[Term]) -> int:
    for t in terms:
        return int(np.shape(t.c if isinstance(t, Linear) else t[0])[-1])
    raise ShapeError("a hierarchy without terms has no dimension")


def _stack(pairs: list[tuple[np.ndarray, np.ndarray]], n: int) -> tuple[np.ndarray, np.ndarray]:
    if not pairs:
        return np.zeros((0, n)), np.zeros(0)
    return np.vstack([M for M, _ in pairs]), np.concatenate([v for _, v in pairs])


def _equalities(
    levels: Sequence[Level], k: int, equalities: Sequence[Equality], handed: np.ndarray | None, n: int
) -> tuple[np.ndarray, np.ndarray]:
    """Global and level-k equalities, and the task rows of every level above frozen at ``handed``."""
    own = [t for t in levels[k] if isinstance(t, Equality)]
    pairs = [(_rows(t.C, n), _f64(t.d)) for t in (*equalities, *own)]
    frozen = [_rows(t.A, n) for j in range(k) for t in levels[j] if isinstance(t, LeastSquares)]
    pairs += [(A, A @ handed) for A in frozen]
    return _stack(pairs, n)


def _inequalities(
    level: Level,
    inequalities: Sequence[Inequality],
    handed: np.ndarray | None,
    n: int,
    relax_at: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Global rows (relaxed to hold at ``handed``) and the level's own rows; ``h = +inf`` rows
    dropped. ``relax_at``: a point at which every row is relaxed to hold as well."""
    glob = [(_rows(t.G, n), _f64(t.h)) for t in inequalities]
    if handed is not None:
        glob = [(G, np.maximum(h, G @ handed)) for G, h in glob]
    own = [(_rows(t.G, n), _f64(t.h)) for t in level if isinstance(t, Inequality)]
    G, h = _stack(glob + own, n)
    if relax_at is not None:
        h = np.maximum(h, G @ relax_at)
    keep = h < np.inf
    return G[keep], h[keep]


def _null_space(
    E: np.ndarray, e: np.ndarray, rank_rtol: float, eq_rtol: float = EQ_RTOL, size: float = 0.0
) -> tuple[np.ndarray, np.ndarray, bool]:
    """``x_p, N, consistent``: every least-squares solution of ``E x = e`` is ``x_p + N y``
    (rows scaled to unit norm; singular values below ``rank_rtol`` times the largest dropped).
    ``size``: the norm of a point known to solve the equalities (the handed point):
    the singular values dropped as rank-deficient leave a residual up to theirs
    times it."""
    n = E.shape[1]
    if E.shape[0] == 0:
        return np.zeros(n), np.eye(n), True
    # each row to unit norm: the rank decision is per row, whatever a level's scale
    # (a task of scale 1e-4 above O(1) ones is held, not dropped as rounding)
    norm = np.linalg.norm(E, axis=1)
    scale_rows = np.where(norm > 0, 1.0 / np.where(norm > 0, norm, 1.0), 0.0)
    E, e = E * scale_rows[:, None], e * scale_rows
    U, s, Vt = np.linalg.svd(E)
    r = int(np.sum(s > rank_rtol * s[0])) if s[0] > 0 else 0
    x_p = Vt[:r].T @ ((U[:, :r].T @ e) / s[:r])
    scale = 1 + np.abs(e) + np.abs(E) @ np.abs(x_p)
    dropped = (s[r] if r < s.size else 0.0) * (1 + max(size, float(np.linalg.norm(x_p))))
    return x_p, Vt[r:].T, bool(np.all(np.abs(E @ x_p - e) <= eq_rtol * scale + dropped))


def _reduced_cost(level: Level, x_p: np.ndarray, N: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``P, q`` with ``f_k(x_p + N y) = ½ yᵀ P y + qᵀ y + const``."""
    d = N.shape[1]
    P, q = np.zeros((d, d)), np.zeros(d)
    for t in level:
        if isinstance(t, LeastSquares):
            A = _rows(t.A, x_p.size)
            sw = np.sqrt(_weights(t, A.shape[0]))
            M, r = sw[:, None] * (A @ N), sw * (_f64(t.b) - A @ x_p)
            P, q = P + 2 * M.T @ M, q - 2 * M.T @ r
        elif isinstance(t, Linear):
            q = q + N.T @ _f64(t.c)
    return (P + P.T) / 2, q


def _satisfies(G: np.ndarray, h: np.ndarray, x: np.ndarray, rtol: float = FEAS_RTOL) -> bool:
    tol = rtol * (1 + np.abs(h) + np.abs(G) @ np.abs(x))
    return bool(np.all(np.isfinite(x)) and np.all(G @ x - h <= tol))


def _definite(P: np.ndarray) -> np.ndarray:
    return P + HESSIAN_SHIFT * (1 + np.max(np.diag(P), initial=0.0)) * np.eye(P.shape[0])


def _clarabel(P: np.ndarray, q: np.ndarray, G: np.ndarray, r: np.ndarray) -> np.ndarray | None:
    """min ½ yᵀ P y + qᵀ y s.t. G y ≤ r, by Clarabel; None where it reports the QP unbounded."""
    settings = clarabel.DefaultSettings()
    settings.verbose = False
    settings.max_iter = 500
    settings.tol_gap_abs = settings.tol_gap_rel = settings.tol_feas = IPM_TOL
    cones = [clarabel.NonnegativeConeT(r.size)] if r.size else []
    sol = clarabel.DefaultSolver(sparse.csc_matrix(np.triu(P)), q, sparse.csc_matrix(G), r, cones, settings).solve()
    if sol.status == clarabel.SolverStatus.DualInfeasible:
        # bounds of 1e12 beside O(1) rows can make Clarabel report a cost that is
        # bounded below (a sum of squares) unbounded: no candidate from it
        return None
    return np.array(sol.x)


def _quadprog(P: np.ndarray, q: np.ndarray, G: np.ndarray, r: np.ndarray) -> np.ndarray | None:
    """The same QP by Goldfarb–Idnani (``Cᵀ y ≥ b`` form) on a definite shift of ``P``."""
    try:
        if r.size == 0:
            return quadprog.solve_qp(_definite(P), -q)[0]
        return quadprog.solve_qp(_definite(P), -q, -G.T, -r)[0]
    except ValueError:  # inconsistent constraints
        return None


def _daqp(P: np.ndarray, q: np.ndarray, G: np.ndarray, r: np.ndarray) -> np.ndarray | None:
    """The same QP by DAQP, whose proximal iteration handles a singular ``P`` (it finds a shifted one infeasible)."""
    lower, sense = np.full(r.size, -1e30), np.zeros(r.size, dtype=np.intc)
    H, A = np.ascontiguousarray(P), np.ascontiguousarray(G)
    y, _, flag, _ = daqp.solve(H, q.copy(), A, r.copy(), lower, sense, primal_tol=DAQP_PRIMAL_TOL)
    return np.asarray(y) if flag > 0 else None


def _unconstrained(P: np.ndarray, q: np.ndarray) -> np.ndarray | None:
    """The least-norm stationary point of the cost, if it has one."""
    y = np.linalg.lstsq(P, -q, rcond=None)[0]
    return y if np.linalg.norm(P @ y + q) <= 1e-9 * (1 + np.linalg.norm(q)) else None


def _active_set(
    solve: QPSolve, P: np.ndarray, q: np.ndarray, G: np.ndarray, r: np.ndarray, scale: np.ndarray
) -> np.ndarray | None:
    """``solve`` on the exact rows, else on the least relaxed rows it finds consistent."""
    for slack in (0.0, *SOLVE_SLACKS):
        y = solve(P, q, G, r + slack * scale)
        if y is not None:
            return y
    return None


def _candidates(P: np.ndarray, q: np.ndarray, G: np.ndarray, r: np.ndarray, scale: np.ndarray) -> list[np.ndarray]:
    if P.shape[0] == 0:
        return [np.zeros(0)]
    ys = [_clarabel(P, q, G, r), *(_active_set(s, P, q, G, r, scale) for s in (_quadprog, _daqp))]
    return [y for y in [*ys, _unconstrained(P, q)] if y is not None]


def truncated_cost(level: Level, rtol: float) -> list[Term]:
    """The level with its least-squares terms as one ``‖M x − c‖²`` whose singular
    values of ``M = W^½ A`` below ``rtol`` (relative) are dropped; its other terms
    kept. For float32 data: rows that depend on each other in exact arithmetic
    are 1e-8 apart, and the cost's curvature between them is rounding, which an
    exact optimum would follow arbitrarily far."""
    ls = [t for t in level if isinstance(t, LeastSquares)]
    if not ls or rtol <= 0:
        return list(level)
    n = _dimension(ls)
    M = np.vstack([np.sqrt(_weights(t, _rows(t.A, n).shape[0]))[:, None] * _rows(t.A, n) for t in ls])
    c = np.concatenate([np.sqrt(_weights(t, _rows(t.A, n).shape[0])) * _f64(t.b) for t in ls])
    U, sv, Vt = np.linalg.svd(M, full_matrices=False)
    keep = sv > rtol * (sv[0] if sv.size else 0.0)
    M = (U[:, keep] * sv[keep]) @ Vt[keep]
    return [LeastSquares(M, c), *(t for t in level if not isinstance(t, LeastSquares))]


def _as_levels(levels: Sequence) -> list[list[Term]]:
    """A level given as one term is a level of that term."""
    return [[lv] if isinstance(lv, (LeastSquares, Linear, Inequality, Equality)) else list(lv) for lv in levels]


def level_optimum(
    levels: Sequence[Level],
    k: int,
    inequalities: Sequence[Inequality] = (),
    equalities: Sequence[Equality] = (),
    handed: ArrayLike | None = None,
    rank_rtol: float = 1e-10,
    eq_rtol: float = EQ_RTOL,
    relax_at: ArrayLike | None = None,
    feas_rtol: float = FEAS_RTOL,
) -> LevelOptimum:
    """The optimum of level ``k`` of the hierarchy, the levels above frozen at ``handed``.

    ``handed`` (``(n,)``) is needed for ``k > 0`` and ignored for ``k = 0``.
    ``eq_rtol``: per-row residual allowed for the equalities (a float32 point
    meets a global equality only to ~1e-6 relative, and the rows frozen at it
    inherit that). ``relax_at``: a point at which every inequality row is relaxed
    to hold, and at its projection onto the equalities (the tested solver's own
    answer, whose violations are judged apart): where the rows leave a set
    without interior, a handed point that is off by rounding can leave it empty. ``feas_rtol``: a candidate's allowed
    violation of each row (relative, as ``FEAS_RTOL``).
    """
    levels = _as_levels(levels)
    n = _dimension([t for lv in levels for t in lv] + list(inequalities) + list(equalities))
    if k > 0 and handed is None:
        raise ConfigurationError("level k > 0 needs the point handed by level k - 1")
    handed = None if k == 0 else _f64(handed)
    size = 0.0 if handed is None else float(np.linalg.norm(handed))
    x_p, N, consistent = _null_space(*_equalities(levels, k, equalities, handed, n), rank_rtol, eq_rtol, size)
    if not consistent:
        return LevelOptimum(x_p, level_cost(levels[k], x_p), False)
    relax = None if relax_at is None else _f64(relax_at)
    G, h = _inequalities(levels[k], inequalities, handed, n, relax)
    if relax is not None:  # and at that point projected onto the equalities, where it is off them by rounding
        h = np.maximum(h, G @ (x_p + N @ (N.T @ (relax - x_p))))
    Gr, r, scale = G @ N, h - G @ x_p, 1 + np.abs(h) + np.abs(G) @ np.abs(x_p)
    # rows constant on the affine set (or with h = -inf) are left to the feasibility check
    solved = (np.linalg.norm(Gr, axis=1) > rank_rtol * np.linalg.norm(G, axis=1)) & np.isfinite(r)
    ys = _candidates(*_reduced_cost(levels[k], x_p, N), Gr[solved], r[solved], scale[solved])
    xs = [x_p + N @ y for y in ys]
    for point in (handed, None if relax_at is None else _f64(relax_at)):
        if point is not None:  # the point projected onto the equalities
            xs.append(x_p + N @ (N.T @ (point - x_p)))
    feasible = [x for x in xs if _satisfies(G, h, x, feas_rtol)]
    if not feasible:
        return LevelOptimum(x_p, level_cost(levels[k], x_p), False)
    best = min(feasible, key=lambda x: level_cost(levels[k], x))
    return LevelOptimum(best, level_cost(levels[k], best), True)


def textbook_hierarchy(
    levels: Sequence[Level],
    inequalities: Sequence[Inequality] = (),
    equalities: Sequence[Equality] = (),
    rank_rtol: float = 1e-10,
) -> list[LevelOptimum]:
    """The exact hierarchy: each level handed the previous level's own optimum; stops after the
    first infeasible level (which is included)."""
    levels = _as_levels(levels)
    out: list[LevelOptimum] = []
    for k in range(len(levels)):
        out.append(level_optimum(levels, k, inequalities, equalities, out[-1].x if out else None, rank_rtol))
        if not out[-1].feasible:
            break
    return out


def lexicographic(costs: Sequence[float], reference_costs: Sequence[float], tol: float) -> int:
    """+1 if ``costs`` (level by level) are worse than ``reference_costs`` at the first level
    where they differ by more than ``tol`` relative (``1 + |ref|``), −1 if better there, 0 if
    equal within ``tol`` on every level."""
    for c, r in zip(costs, reference_costs):
        e = (c - r) / (1.0 + abs(r))
        if e > tol:
            return 1
        if e < -tol:
            return -1
    return 0
