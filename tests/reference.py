"""Float64 CPU reference for hierarchies: Clarabel, level by level, with the
freezing written as explicit equalities ``A_j x = A_j x*`` (DESIGN §1)."""

import clarabel
import numpy as np
import scipy.sparse as sp

from qpjax.terms import Equality, Inequality, LeastSquares, Linear


def _terms(level):
    return (level,) if isinstance(level, (LeastSquares, Linear, Inequality, Equality)) else tuple(level)


def solve_qp64(P, q, G, h, C, d):
    """min ½xᵀPx + qᵀx s.t. Gx ≤ h, Cx = d. Returns (x, ok)."""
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
    ok = str(sol.status) in ("Solved", "AlmostSolved")
    return np.array(sol.x), ok


def _independent_rows(C, d, rtol=1e-9):
    """The same affine set ``{x : C x = d}`` with linearly independent rows (SVD in
    float64): interior-point solvers fail on redundant equalities. Inconsistent
    rows are kept as a residual equality, so infeasibility is still detected."""
    if len(C) == 0:
        return C, d
    U, s, Vt = np.linalg.svd(C, full_matrices=False)
    keep = s > rtol * s[0]
    C2, d2 = (s[keep, None] * Vt[keep]), U[:, keep].T @ d
    residual = d - U[:, keep] @ d2
    if np.max(np.abs(residual)) > 1e-7 * (1 + np.max(np.abs(d))):
        return C, d  # inconsistent: let the solver report it
    return C2, d2


def reference_hierarchy(levels, inequalities=(), equalities=(), eps=1e-6):
    """Returns (level_x list, solved list); stops at the first unsolved level."""
    levels = [levels] if isinstance(levels, (LeastSquares, Linear)) else list(levels)
    f64 = lambda a: np.asarray(a, np.float64)
    all_terms = [t for lv in levels for t in _terms(lv)] + list(inequalities) + list(equalities)
    first = all_terms[0]
    n = f64(first[0]).shape[-1] if not isinstance(first, Linear) else f64(first.c).shape[0]
    frozen_A, frozen_b = [], []
    xs, solved = [], []
    for lv in levels:
        terms = _terms(lv)
        H = np.zeros((n, n)); g = np.zeros(n)
        for t in terms:
            if isinstance(t, LeastSquares):
                A, b = f64(t.A), f64(t.b)
                w = np.broadcast_to(f64(t.weight), b.shape)
                H += 2 * (A.T * w) @ A
                g -= 2 * A.T @ (w * b)
            elif isinstance(t, Linear):
                g += f64(t.c)
        H = H + np.diag(np.where(np.diag(H) < eps, eps, 0.0))
        ineq = list(inequalities) + [t for t in terms if isinstance(t, Inequality)]
        eq = list(equalities) + [t for t in terms if isinstance(t, Equality)]
        G = np.vstack([f64(t.G) for t in ineq]) if ineq else np.zeros((0, n))
        h = np.concatenate([f64(t.h) for t in ineq]) if ineq else np.zeros(0)
        C = np.vstack([f64(t.C) for t in eq] + frozen_A) if (eq or frozen_A) else np.zeros((0, n))
        d = np.concatenate([f64(t.d) for t in eq] + frozen_b) if (eq or frozen_A) else np.zeros(0)
        C, d = _independent_rows(C, d)
        if len(C) == n:  # x is fully determined: no interior for an interior-point solver
            x = np.linalg.solve(C, d)
            ok = np.all(G @ x - h <= 1e-7 * (1 + np.abs(h)))
        else:
            x, ok = solve_qp64(H, g, G, h, C, d)
        if not ok:
            solved.append(False)
            break
        xs.append(x); solved.append(True)
        for t in terms:
            if isinstance(t, LeastSquares):
                frozen_A.append(f64(t.A)); frozen_b.append(f64(t.A) @ x)
    return xs, solved
