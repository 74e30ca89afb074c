"""Float64 CPU reference for hierarchies: level by level, with the freezing
written as explicit equalities ``A_j x = A_j x*`` (docs/design.md §1), each level QP
solved by Clarabel and DAQP in float64 (:func:`solve_qp64`)."""

import clarabel
import numpy as np
import scipy.sparse as sp

from qpjax.solver.terms import Equality, Inequality, LeastSquares, Linear

ON_ROW_RTOL = 1e-5  # a frozen_at point this close to a bound (relative) is on it


def _terms(level):
    return (level,) if isinstance(level, (LeastSquares, Linear, Inequality, Equality)) else tuple(level)


def _clarabel(P, q, G, h, C, d):
    n = P.shape[0]
    A = np.vstack([C, G]) if (len(C) + len(G)) else np.zeros((0, n))
    b = np.concatenate([d, h])
    cones = []
    if len(C):
        cones.append(clarabel.ZeroConeT(len(C)))
    if len(G):
        cones.append(clarabel.NonnegativeConeT(len(G)))
    settings = clarabel.DefaultSettings()
    settings.verbose = False
    settings.tol_gap_abs = settings.tol_gap_rel = settings.tol_feas = 1e-10
    settings.tol_ktratio = 1e-9
    solver = clarabel.DefaultSolver(sp.csc_matrix(np.triu(P)), q, sp.csc_matrix(A), b, cones, settings)
    sol = solver.solve()
    z = np.array(sol.z)[len(C) :]
    return np.array(sol.x), str(sol.status) in ("Solved", "AlmostSolved"), z


def _daqp(P, q, G, h):
    import daqp

    if len(G) == 0:
        return np.linalg.lstsq(P, -q, rcond=None)[0], True, np.zeros(0)
    y, _, flag, info = daqp.solve(
        np.ascontiguousarray(P),
        np.ascontiguousarray(q),
        np.ascontiguousarray(G),
        np.ascontiguousarray(h),
        np.full(len(h), -1e30),
        np.zeros(len(h), np.int32),
        primal_tol=1e-7,
        eps_prox=-1e-6,
    )
    return np.asarray(y), flag == 1, np.maximum(np.asarray(info["lam"]), 0.0)


def solve_qp64(P, q, G, h, C, d, x_near=None, near_rows=None, duals=False, rank_rtol=1e-10):
    """min ½xᵀPx + qᵀx s.t. Gx ≤ h, Cx = d. Returns (x, ok), and the inequality
    duals ``z (p,)`` with ``duals=True``.

    The equalities are eliminated first (``x = x_p + N y``, ``N`` an SVD
    null-space basis of ``C``); the inequality QP in ``y`` is solved by two
    float64 solvers, Clarabel (interior point) and DAQP (active set), and the
    feasible answer (1e-6 relative) with the lower cost is kept. Both are needed:
    where the feasible set has no interior (a saturated level frozen by
    equalities) Clarabel can report "Solved" at a clearly suboptimal point, and
    DAQP's tolerance can make a zero-width set look infeasible. ``x_near``: a
    point known to be feasible up to a solver's tolerance (the level above's
    solution); the first ``near_rows`` bounds (default all) are relaxed to keep
    it feasible. ``rank_rtol``: singular values of ``C`` below it (relative)
    count as zero."""
    n = P.shape[0]
    if x_near is not None and len(G):
        near = np.arange(len(G)) < (len(G) if near_rows is None else near_rows)
        h = np.where(near, np.maximum(h, G @ x_near), h)
    if len(C):
        U, sv, Vt = np.linalg.svd(C)
        rank = int(np.sum(sv > rank_rtol * sv[0]))
        x_p = Vt[:rank].T @ ((U[:, :rank].T @ d) / sv[:rank])
        N = Vt[rank:].T
    else:
        x_p, N = np.zeros(n), np.eye(n)
    # rows dropped as dependent (rank_rtol) leave a residual of their size
    x_size = max(np.linalg.norm(x_p), 0.0 if x_near is None else np.linalg.norm(x_near))
    dropped = 10 * rank_rtol * (sv[0] if len(C) else 0.0) * (1 + x_size)
    consistent = np.all(np.abs(C @ x_p - d) <= 1e-7 * (1 + np.abs(d)) + dropped)
    if N.shape[1] == 0:
        ok = consistent and np.all(G @ x_p - h <= 1e-6 * (1 + np.abs(h)))
        return (x_p, bool(ok), np.zeros(len(h))) if duals else (x_p, bool(ok))
    Pr = N.T @ P @ N
    qr = N.T @ (P @ x_p + q)
    Gr, hr = G @ N, h - G @ x_p
    # a row that the equalities hold constant is no inequality in y (a ~1e-9
    # remainder with a ~1e-9 negative bound would cut the line short); the
    # answer is checked against it in x below
    held = np.max(np.abs(Gr), axis=1, initial=0.0) <= rank_rtol * (1 + np.max(np.abs(G), axis=1, initial=0.0))
    Gr, hr = Gr[~held], hr[~held]
    best, best_cost, best_z = None, np.inf, None
    m = Pr.shape[0]
    for y, ok, z in (_clarabel(Pr, qr, Gr, hr, np.zeros((0, m)), np.zeros(0)), _daqp(Pr, qr, Gr, hr)):
        x = x_p + N @ y
        feasible = consistent and np.all(G @ x - h <= 1e-6 * (1 + np.abs(h)))
        cost = 0.5 * x @ P @ x + q @ x
        if ok and feasible and np.all(np.isfinite(x)) and cost < best_cost:
            best, best_cost = x, cost
            best_z = np.zeros(len(h))
            best_z[~held] = z
    if best is None:
        best, ok, best_z = x_p, False, np.zeros(len(h))
    else:
        ok = True
    return (best, ok, best_z) if duals else (best, ok)


def reference_hierarchy(levels, inequalities=(), equalities=(), eps=1e-6, rank_rtol=None, frozen_at=None):
    """Returns (level_x list, solved list); stops at the first unsolved level.

    ``frozen_at``: per level above the last, a point (another solver's level
    solution): level ``k`` is solved with the rows of every level above frozen
    at their values at ``frozen_at[k − 1]`` (the point that solver handed level
    ``k``) instead of at this reference's own solutions, and a row strongly
    active at this reference's level ``j`` is frozen only where ``frozen_at[j]``
    is on it (``ON_ROW_RTOL``): the reference of each level *given what the
    levels above achieved*.

    ``rank_rtol``: relative rank tolerance of the frozen rows; None: 1e-10 for
    float64 input, 1e-6 for float32 input (a Jacobian column that is zero in
    exact arithmetic is ~1e-8 in float32 data, and must not pin a variable)."""
    levels = [levels] if isinstance(levels, (LeastSquares, Linear)) else list(levels)
    f64 = lambda a: np.asarray(a, np.float64)
    all_terms = [t for lv in levels for t in _terms(lv)] + list(inequalities) + list(equalities)
    if rank_rtol is None:
        single = any(np.asarray(a).dtype == np.float32 for t in all_terms for a in t)
        rank_rtol = 1e-6 if single else 1e-10
    first = all_terms[0]
    n = f64(first[0]).shape[-1] if not isinstance(first, Linear) else f64(first.c).shape[0]
    frozen_A, frozen_b = [], []
    xs, solved = [], []
    for lv in levels:
        terms = _terms(lv)
        H = np.zeros((n, n))
        g = np.zeros(n)
        for t in terms:
            if isinstance(t, LeastSquares):
                A, b = f64(t.A), f64(t.b)
                w = np.broadcast_to(f64(1.0 if t.weight is None else t.weight), b.shape)
                H += 2 * (A.T * w) @ A
                g -= 2 * A.T @ (w * b)
            elif isinstance(t, Linear):
                g += f64(t.c)
        H = H + np.diag(np.where(np.diag(H) < eps, eps, 0.0))
        ineq = list(inequalities) + [t for t in terms if isinstance(t, Inequality)]
        eq = list(equalities) + [t for t in terms if isinstance(t, Equality)]
        G = np.vstack([f64(t.G) for t in ineq]) if ineq else np.zeros((0, n))
        h = np.concatenate([f64(t.h) for t in ineq]) if ineq else np.zeros(0)
        G = np.where(np.isposinf(h)[:, None], 0.0, G)  # h = +inf: no constraint
        h = np.where(np.isposinf(h), 1.0, h)
        C = np.vstack([f64(t.C) for t in eq] + frozen_A) if (eq or frozen_A) else np.zeros((0, n))
        k = len(xs)
        if frozen_at is not None and k:
            # every row frozen above at the one point the level above reached: the
            # rows are consistent, where freezing each level at its own point would
            # leave them O(tolerance) apart
            frozen_b = [blk @ f64(frozen_at[k - 1]) for blk in frozen_A]
        d = np.concatenate([f64(t.d) for t in eq] + frozen_b) if (eq or frozen_A) else np.zeros(0)
        n_global = sum(len(f64(t.h)) for t in inequalities)  # rows the level above also met
        near = None if not xs else (f64(frozen_at[k - 1]) if frozen_at is not None else xs[-1])
        x, ok, z = solve_qp64(H, g, G, h, C, d, near, n_global, duals=True, rank_rtol=rank_rtol)
        if not ok:
            solved.append(False)
            break
        xs.append(x)
        solved.append(True)
        # (with frozen_at, the values are taken again at the next level's point)
        for t in terms:
            if isinstance(t, LeastSquares):
                frozen_A.append(f64(t.A))
                frozen_b.append(f64(t.A) @ x)
        # strongly active global rows hold at every optimum of this level (strict
        # complementarity): frozen as equalities. Without this, where a saturated
        # level leaves the next a set with no interior, Clarabel reported "Solved"
        # at points up to 25 % worse than DAQP's and qpjax's, and DAQP failed
        # (measured on saturated 3-level Panda controllers)
        zg, Gg, hg = z[:n_global], G[:n_global], h[:n_global]
        strong = (zg > 1e-6 * (1 + np.max(zg, initial=0))) & (np.abs(Gg @ x - hg) <= 1e-7 * (1 + np.abs(hg)))
        if frozen_at is not None and k < len(frozen_at):
            # given another solver's point: a row it left is no row it achieved
            x_given = f64(frozen_at[k])
            scale = 1 + np.abs(hg) + np.abs(Gg) @ np.abs(x_given)
            strong &= np.abs(Gg @ x_given - hg) <= ON_ROW_RTOL * scale
        if np.any(strong):  # at their value (within the solver's tolerance of the bound)
            frozen_A.append(Gg[strong])
            frozen_b.append(Gg[strong] @ x)
    return xs, solved


def lexicographic(costs, reference_costs, tol):
    """+1 if ``costs`` (level by level) are worse than ``reference_costs`` at the
    first level where they differ by more than ``tol`` relative (``1 + |ref|``),
    −1 if better there, 0 if equal within ``tol`` on every level. Better at a
    higher level within its tolerance lets the levels below differ."""
    for c, r in zip(costs, reference_costs):
        e = (c - r) / (1.0 + abs(r))
        if e > tol:
            return 1
        if e < -tol:
            return -1
    return 0
