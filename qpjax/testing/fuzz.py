"""Random hierarchies for fuzzing, in seeded classes, and the check of a solve's
claims against the float64 reference (used by ``benchmarks/fuzz.py`` and the
seeded fuzz test). See ``benchmarks/fuzz.py`` for the classes and tolerances."""

from __future__ import annotations

import numpy as np

from qpjax.solver.terms import Equality, Inequality, LeastSquares
from qpjax.testing.reference import reference_hierarchy

CLASSES = ("plain", "saturated", "local_infeasible", "cost_scale", "row_scale", "huge_bounds", "bad_values")
COST_TOL = {np.float32: 1e-3, np.float64: 1e-5}  # the status tolerance in float64
VIOLATION_TOL = {np.float32: 2e-3, np.float64: 1e-5}
# relative rounding of a task residual A x − b in the working dtype (~100 eps): with
# costs of 1e8 beside O(1) ones, float32 cannot give a cost better than this
ROUNDING = {np.float32: 1e-5, np.float64: 1e-13}
# (n, rows per level, general inequality rows, level-local rows on level 1, equalities)
STRUCTURES = [
    (4, (2, 4), 2, 1, 0),
    (6, (3, 6), 4, 1, 1),
    (7, (6, 7), 6, 2, 0),
    (5, (2, 2, 5), 3, 1, 1),
    (7, (3, 3, 2, 7), 4, 1, 0),
    (3, (3,), 2, 0, 0),
]


def draw(structure, cls, rng):
    """One problem of ``structure`` in class ``cls``: numpy float64 arrays."""
    n, rows, p_gen, p_local, m_eq = structure
    levels = []
    for r in rows:
        A = rng.normal(size=(r, n))
        if rng.random() < 0.3 and r > 1:
            A[-1] = A[0] * rng.normal()  # rank-deficient
        b = rng.normal(size=r) * 2.0
        w = rng.uniform(0.1, 3.0, size=r)
        levels.append([A, b, w])
    u = rng.uniform(0.3, 2.0, size=n)
    if cls == "saturated":
        u *= 0.05
        levels[0][1] *= 10.0
    G_box = np.vstack([np.eye(n), -np.eye(n)])
    h_box = np.concatenate([u, u])
    G_gen = rng.normal(size=(p_gen, n))
    h_gen = np.abs(rng.normal(size=p_gen)) + 0.2
    G_loc = rng.normal(size=(p_local, n))
    h_loc = np.abs(rng.normal(size=p_local)) + 0.2
    if cls == "local_infeasible" and p_local:
        j = rng.integers(n)
        G_loc[0] = 0.0
        G_loc[0, j] = -1.0
        h_loc[0] = -(u[j] + rng.uniform(0.1, 1.0))  # x_j >= u_j + margin: outside the box
    if cls == "cost_scale":
        k = rng.integers(len(levels))
        s = 10.0 ** rng.uniform(3, 4)
        levels[k][0] = levels[k][0] * s
        levels[k][1] = levels[k][1] * s
    if cls == "row_scale":
        G_gen = G_gen * 10.0 ** rng.uniform(-3, 3, size=(p_gen, 1))
        h_gen = h_gen * 10.0 ** rng.uniform(-1, 3, size=p_gen)
        h_box = h_box * 10.0 ** rng.uniform(0, 3)
    if cls == "huge_bounds":
        mask = rng.random(2 * n) < 0.4
        h_box = np.where(mask, np.where(rng.random(2 * n) < 0.5, np.inf, 10.0 ** rng.uniform(6, 12, size=2 * n)), h_box)
    C = rng.normal(size=(m_eq, n))
    d = C @ (rng.uniform(-0.3, 0.3, size=n) * np.minimum(u, 1.0))
    arrays = {
        "levels": levels,
        "G_box": G_box,
        "h_box": h_box,
        "G_gen": G_gen,
        "h_gen": h_gen,
        "G_loc": G_loc,
        "h_loc": h_loc,
        "C": C,
        "d": d,
    }
    if cls == "bad_values":
        bad = rng.choice([np.nan, np.inf, -np.inf])
        where = rng.choice(["A", "b", "w", "G", "h"])
        if where in ("A", "b", "w"):
            lv = levels[rng.integers(len(levels))]
            a = lv[{"A": 0, "b": 1, "w": 2}[where]]
            a.flat[rng.integers(a.size)] = bad if where != "w" else (np.nan if bad != np.inf else np.inf)
        elif where == "G":
            G_gen.flat[rng.integers(G_gen.size)] = bad
        else:
            h_gen[rng.integers(len(h_gen))] = bad
    return arrays


def terms(arrays, dtype):
    """(levels, inequalities, equalities) of qpjax terms in ``dtype``."""
    c = lambda a: np.asarray(a, dtype)
    levels = [[LeastSquares(c(A), c(b), c(w))] for A, b, w in arrays["levels"]]
    if len(arrays["h_loc"]) and len(levels) > 1:
        levels[1].append(Inequality(c(arrays["G_loc"]), c(arrays["h_loc"])))
    ineq = [Inequality(c(arrays["G_box"]), c(arrays["h_box"])), Inequality(c(arrays["G_gen"]), c(arrays["h_gen"]))]
    eq = [Equality(c(arrays["C"]), c(arrays["d"]))] if len(arrays["d"]) else []
    return levels, ineq, eq


def _violation(t, x):
    G, h = np.asarray(t.G, np.float64), np.asarray(t.h, np.float64)
    finite = np.isfinite(h)
    scale = 1 + np.abs(h[finite]) + np.abs(G[finite]) @ np.abs(x)
    return np.max((G[finite] @ x - h[finite]) / scale, initial=0.0)


def check(args):
    """Compare one problem's claims with the reference: ``(failures, note)``.

    The levels claimed solved must be feasible (every global row and the level's
    own rows, at that level's ``x``), and their costs not worse than the
    reference's, lexicographically. Where the reference solves fewer levels than
    claimed and the claim passes both checks, the note is ``"stricter
    reference"``: the reference freezes a level's active rows exactly, while a
    level within its cost tolerance may leave them.

    A level below the top whose cost is worse than the exact reference's is
    judged again, and so is every level below it, each against the reference
    *given the solution qpjax handed it* (the rows of every level above frozen
    at qpjax's solution of the level just above, and the rows strongly active
    there where that point is on them): a level solved within its tolerance
    leaves the rows it freezes ``O(√tolerance)`` from the exact optimum's, and
    the optimum of the level below moves with them. Passing that, the note is
    ``"within tolerance given the levels above"``."""
    arrays, dtype, x, num_levels_solved, level_x = args
    fails = []
    if not (np.all(np.isfinite(x)) and np.all(np.isfinite(level_x))):
        fails.append("non-finite x")
    k = int(num_levels_solved)
    if k == 0:
        return fails, None
    levels, ineq, eq = terms(arrays, dtype)  # the values qpjax saw
    try:
        xs, ok = reference_hierarchy(levels[:k], ineq, eq)
    except Exception as e:  # noqa: BLE001  (a reference failure is reported, not raised)
        return fails + [f"reference error {type(e).__name__}"], None
    r = sum(ok)
    if r == 0:
        return fails + ["reference cannot solve level 0"], None
    x64 = np.asarray(x, np.float64)
    worse = _worse_level(levels[:r], dtype, x64, xs[r - 1])
    note = None
    if worse is not None and worse[0] > 0:
        # a level below the top is judged given what the levels above achieved: its
        # optimum moves with their values, which a solve within tolerance leaves
        # O(√tolerance) from the exact ones
        worse = _worse_given_above(levels[:r], ineq, eq, dtype, x64, level_x, worse[0])
        if worse is None:
            note = "within tolerance given the levels above"
    if worse is not None:
        fails.append(worse[1])
    for j in range(k):
        xj = np.asarray(level_x[j], np.float64)
        for t in list(ineq) + [t for t in levels[j] if isinstance(t, Inequality)]:
            v = _violation(t, xj)
            if v > VIOLATION_TOL[dtype]:
                fails.append(f"level {j} violation {v:.3g}")
    for t in eq:
        v = np.max(
            np.abs(np.asarray(t.C, np.float64) @ x64 - np.asarray(t.d, np.float64))
            / (1 + np.abs(np.asarray(t.d, np.float64))),
            initial=0.0,
        )
        if v > VIOLATION_TOL[dtype]:
            fails.append(f"equality residual {v:.3g}")
    return fails, ("stricter reference" if r < k and not fails else note if not fails else None)


def _worse_level(levels, dtype, x, x_ref, start=0):
    """``(level, message)`` of the first level whose cost at ``x`` is worse than at
    ``x_ref`` beyond ``COST_TOL`` (relative) plus the rounding allowance, or None
    (also where a level above is better than the reference beyond the tolerance:
    the levels below may then differ). ``start``: the number of ``levels[0]``."""
    for k, lv in enumerate(levels, start):
        a = b = allowance = 0.0
        for t in lv:
            if not isinstance(t, LeastSquares):
                continue
            A, y, w = (np.asarray(v, np.float64) for v in t)
            w = np.broadcast_to(w, y.shape)
            r_q, r_ref = A @ x - y, A @ x_ref - y
            a, b = a + np.sum(w * r_q**2), b + np.sum(w * r_ref**2)
            e = ROUNDING[dtype] * (np.abs(y) + np.abs(A) @ np.abs(x))  # r's rounding in the working dtype
            allowance += np.sum(w * (2 * np.abs(r_ref) * e + e**2))
        if a - b > COST_TOL[dtype] * (1 + abs(b)) + allowance:
            return k, f"level {k} cost {a:.6g} vs reference {b:.6g} (allowance {allowance:.3g})"
        if b - a > COST_TOL[dtype] * (1 + abs(b)) + allowance:
            return None
    return None


def _worse_given_above(levels, ineq, eq, dtype, x, level_x, first):
    """``(level, message)`` of the first level from ``first`` on whose cost at ``x``
    is worse than the reference's optimum *given the level above's solution*
    (``reference_hierarchy(frozen_at=level_x[:j])``), or None."""
    for j in range(first, len(levels)):
        cond, ok = reference_hierarchy(levels[: j + 1], ineq, eq, frozen_at=[level_x[i] for i in range(j)])
        if len(cond) <= j or not all(ok):
            return j, f"level {j}: the reference given the levels above cannot solve it"
        worse = _worse_level([levels[j]], dtype, x, cond[j], start=j)
        if worse is not None:
            return j, worse[1] + " given the levels above"
    return None
