"""Random hierarchies for fuzzing, in seeded classes, and the check of a solve's
claims against the textbook float64 reference (:mod:`qpjax.testing.textbook`;
used by ``benchmarks/fuzz.py`` and the seeded fuzz test). See
``benchmarks/fuzz.py`` for the classes and tolerances."""

from __future__ import annotations

import numpy as np

from qpjax.solver.terms import Equality, Inequality, LeastSquares
from qpjax.testing.textbook import level_cost, level_optimum, truncated_cost

CLASSES = (
    "plain",
    "saturated",
    "local_infeasible",
    "cost_scale",
    "tiny_scale",
    "zero_weight",
    "row_scale",
    "huge_bounds",
    "bad_values",
)
COST_TOL = {np.float32: 1e-3, np.float64: 1e-5}  # the status tolerance in float64
VIOLATION_TOL = {np.float32: 2e-3, np.float64: 1e-5}
# relative rounding of a task residual A x − b in the working dtype (~100 eps): with
# costs of 1e8 beside O(1) ones, float32 cannot give a cost better than this
ROUNDING = {np.float32: 1e-5, np.float64: 1e-13}
# (n, rows per level, general inequality rows, level-local rows, equalities, the level with the local rows)
STRUCTURES = [
    (4, (2, 4), 2, 1, 0, 1),
    (6, (3, 6), 4, 1, 1, 1),
    (7, (6, 7), 6, 2, 0, 1),
    (5, (2, 2, 5), 3, 1, 1, 1),
    (7, (3, 3, 2, 7), 4, 1, 0, 1),
    (3, (3,), 2, 0, 0, 0),
    (4, (2, 3), 2, 1, 0, 0),
    (6, (3, 2, 6), 4, 2, 0, 0),
]


def draw(structure, cls, rng):
    """One problem of ``structure`` in class ``cls``: numpy float64 arrays."""
    n, rows, p_gen, p_local, m_eq, _ = structure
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
    if cls == "tiny_scale":
        k = rng.integers(len(levels))
        s = 10.0 ** rng.uniform(-4, -3)
        levels[k][0] = levels[k][0] * s
        levels[k][1] = levels[k][1] * s
    if cls == "zero_weight":  # a level (or some of its rows) of weight 0: a task switched off by its gain
        k = rng.integers(len(levels))
        w = levels[k][2]
        levels[k][2] = np.where(rng.random(len(w)) < 0.5, 0.0, w) if rng.random() < 0.5 else 0.0 * w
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
        "local_level": structure[5],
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
    at = arrays.get("local_level", 1)
    if len(arrays["h_loc"]) and len(levels) > at:
        levels[at].append(Inequality(c(arrays["G_loc"]), c(arrays["h_loc"])))
    ineq = [Inequality(c(arrays["G_box"]), c(arrays["h_box"])), Inequality(c(arrays["G_gen"]), c(arrays["h_gen"]))]
    eq = [Equality(c(arrays["C"]), c(arrays["d"]))] if len(arrays["d"]) else []
    return levels, ineq, eq


def _violation(t, x):
    G, h = np.asarray(t.G, np.float64), np.asarray(t.h, np.float64)
    finite = np.isfinite(h)
    scale = 1 + np.abs(h[finite]) + np.abs(G[finite]) @ np.abs(x)
    return np.max((G[finite] @ x - h[finite]) / scale, initial=0.0)


def _level_allowance(level, dtype, x, x_ref):
    """What rounding the residual ``A x − b`` to ``ROUNDING × (|b| + |A||x|)`` per row
    allows a level's cost to differ by, and the reference's own float64
    rounding at its point (which lies at a bound of 1e11 where the optimum is
    that far)."""
    allowance = 0.0
    for t in level:
        if isinstance(t, LeastSquares):
            A, y, w = (np.asarray(v, np.float64) for v in t)
            w = np.broadcast_to(w, y.shape)
            e = ROUNDING[dtype] * (np.abs(y) + np.abs(A) @ np.abs(x))
            e += ROUNDING[np.float64] * (np.abs(y) + np.abs(A) @ np.abs(x_ref))
            allowance += np.sum(w * (2 * np.abs(A @ x_ref - y) * e + e**2))
    return allowance


def _finite_level(level):
    """Every entry finite (an inequality bound of ``+inf`` is no row, and allowed)."""
    ok = lambda a: np.all(np.isfinite(np.asarray(a, np.float64)))
    for t in level:
        if isinstance(t, Inequality):
            h = np.asarray(t.h, np.float64)
            if not (ok(t.G) and np.all(np.isfinite(h) | np.isposinf(h))):
                return False
        elif not all(ok(a) for a in t if a is not None):
            return False
    return True


EQ_RTOL = {np.float32: 1e-4, np.float64: 1e-8}  # the handed point meets the equalities to the dtype's rounding
# singular values of the held rows below this (relative) are the data's rounding: a row that
# depends on others in exact arithmetic is 1e-8 off in float32 data, and pins no direction
RANK_RTOL = {np.float32: 1e-6, np.float64: 1e-10}
# a point handed down in float32 meets the equalities to ~1e-6: projected onto them it meets the rows to this
FEAS_RTOL = {np.float32: 1e-6, np.float64: 1e-7}
# and likewise of a level's weighted cost rows: their curvature below this is the data's rounding
COST_RANK_RTOL = {np.float32: 1e-6, np.float64: 0.0}


def _judged(levels, k, dtype):
    """The levels with level ``k``'s cost as judged in ``dtype``
    (:func:`qpjax.testing.textbook.truncated_cost` at ``COST_RANK_RTOL``)."""
    return [truncated_cost(lv, COST_RANK_RTOL[dtype]) if j == k else lv for j, lv in enumerate(levels)]


def judge(levels, ineq, eq, dtype, x, num_levels_solved, level_x, cost_tol=None, violation_tol=None):
    """The failures of one solve's claims against the textbook reference.

    Every level ``j`` claimed solved is judged against the float64 optimum of
    level ``j`` *given the solution qpjax handed it* (``level_x[j − 1]``; the
    task rows of every level above held there, no inequality frozen;
    :func:`qpjax.testing.textbook.level_optimum`): its cost at its own solution
    and at the command ``x`` (what the levels below did to it) may not exceed
    that optimum by more than ``cost_tol × (1 + |cost|)`` plus the rounding
    allowance, and its solution must meet every global row and its own rows
    (``violation_tol``, relative to ``1 + |h_i| + |G_i||x|``). Where the rows
    leave a set without interior that the handed point's rounding empties, the
    reference's rows are relaxed to hold at qpjax's own solution (whose
    violations are judged apart). A level whose
    data are not finite may not be claimed. In float32 the judged cost drops the
    curvature of its rows below ``COST_RANK_RTOL`` (the data's rounding).
    Defaults: ``COST_TOL`` and ``VIOLATION_TOL`` of ``dtype``."""
    cost_tol = COST_TOL[dtype] if cost_tol is None else cost_tol
    violation_tol = VIOLATION_TOL[dtype] if violation_tol is None else violation_tol
    fails = []
    if not (np.all(np.isfinite(x)) and np.all(np.isfinite(level_x))):
        fails.append("non-finite x")
    finite_glob = all(_finite_level([t]) for t in list(ineq) + list(eq))
    x64 = np.asarray(x, np.float64)
    lx = np.asarray(level_x, np.float64)
    k = int(num_levels_solved)
    for j in range(k):
        if not (finite_glob and _finite_level(levels[j])):
            fails.append(f"level {j} claimed with non-finite data")
            continue
        handed = lx[j - 1] if j else None
        try:
            tol = dict(rank_rtol=RANK_RTOL[dtype], eq_rtol=EQ_RTOL[dtype])
            judged = _judged(levels, j, dtype)
            ref = level_optimum(judged, j, ineq, eq, handed, **tol)
            if not ref.feasible:  # a set without interior, emptied by the handed point's rounding
                ref = level_optimum(judged, j, ineq, eq, handed, relax_at=lx[j], feas_rtol=FEAS_RTOL[dtype], **tol)
        except Exception as e:  # noqa: BLE001  (a reference failure is reported, not raised)
            fails.append(f"level {j}: reference error {type(e).__name__}: {e}")
            continue
        if not ref.feasible:
            fails.append(f"level {j}: the reference finds it infeasible given the level above")
            continue
        for where, xj in (("its solution", lx[j]), ("the command", x64)):
            c = level_cost(judged[j], xj)
            bound = cost_tol * (1 + abs(ref.cost)) + _level_allowance(levels[j], dtype, xj, ref.x)
            if c - ref.cost > bound:
                fails.append(f"level {j} cost {c:.6g} at {where} vs reference {ref.cost:.6g} given the level above")
        for t in list(ineq) + [t for t in levels[j] if isinstance(t, Inequality)]:
            v = _violation(t, lx[j])
            if v > violation_tol:
                fails.append(f"level {j} violation {v:.3g}")
    for t in eq:
        C, d = np.asarray(t.C, np.float64), np.asarray(t.d, np.float64)
        if k and np.all(np.isfinite(C)) and np.all(np.isfinite(d)):
            v = np.max(np.abs(C @ x64 - d) / (1 + np.abs(d) + np.abs(C) @ np.abs(x64)), initial=0.0)
            if v > violation_tol:
                fails.append(f"equality residual {v:.3g}")
    return fails


def check(args):
    """One fuzz problem's claims judged (:func:`judge`): ``(failures, note)``;
    ``note`` is ``"false failure"`` where the first level not claimed is one the
    reference solves given the level above (finite data)."""
    arrays, dtype, x, num_levels_solved, level_x = args
    levels, ineq, eq = terms(arrays, dtype)  # the values qpjax saw
    fails = judge(levels, ineq, eq, dtype, x, num_levels_solved, level_x)
    k = int(num_levels_solved)
    finite = all(_finite_level([t]) for t in list(ineq) + list(eq))
    note = None
    if not fails and k < len(levels) and finite and _finite_level(levels[k]):
        lx = np.asarray(level_x, np.float64)
        try:
            handed = lx[k - 1] if k else None
            tol = dict(rank_rtol=RANK_RTOL[dtype], eq_rtol=EQ_RTOL[dtype])
            nxt = level_optimum(_judged(levels, k, dtype), k, ineq, eq, handed, **tol)
            note = "false failure" if nxt.feasible else None
        except Exception:  # noqa: BLE001
            note = None
    return fails, note
