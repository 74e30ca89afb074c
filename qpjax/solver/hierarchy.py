"""The mixed-priority hierarchy: levels of weighted tasks, solved in order.

Level ``k`` (0 is the highest) solves

    x*_k = argmin_x  Σ_{i ∈ k} ‖A_i x − b_i‖²_{W_i}  (+ cᵀx on the lowest level)
                      + ε Σ_{j : H_jj < ε} x_j²
           s.t.      G x ≤ h,  C x = d                      (global: every level)
                     G_k x ≤ h_k,  C_k x = d_k              (level k only)
                     A_j x = A_j x*_{k−1}   for every least-squares term j above k

and the answer is ``x*`` of the last level solved. The loop over levels is a
Python loop over static structure: it unrolls into one jitted function.

Freezing (``SolverOptions.method``):

* ``"nullspace"``: stack ``F = [C; A_j (j above k); C_k]``, take ``x = x_b + P z``
  with ``x_b = x*_{k−1} + F⁺ r`` (``r`` the equality residual) and ``P`` the
  projector onto ``null(F)`` (:mod:`qpjax.solver.nullspace`); the level QP is then in
  ``z`` with inequalities only. Redundant rows cost nothing and
  the frozen values hold to the rank tolerance.
* ``"band"``: ``|A_j x − A_j x*_{k−1}| ≤ band`` as inequalities; equalities go to
  the solver as they are.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from qpjax.errors import ConfigurationError, ShapeError
from qpjax.solver import linalg, nullspace
from qpjax.solver.linalg import full_precision
from qpjax.solver.options import SolverOptions
from qpjax.solver.qp import duality_gap, kkt_residual, row_violation, solve_qp
from qpjax.solver.status import Status
from qpjax.solver.terms import Equality, Inequality, LeastSquares, Linear


class HierarchySolution(NamedTuple):
    """Result of :func:`solve_hierarchy` (leading batch axes under ``vmap``).

    Attributes:
        x: ``(n,)`` solution of the last level solved, or the fallback.
        status: ``int32`` :class:`qpjax.Status`.
        num_levels_solved: ``int32``, consecutive levels solved from the top.
        level_solved: ``(L,) bool``, each level on its own (a level below a failed
            one is computed from the last good solution).
        converged: ``(L,) bool``, each level's KKT residual below the status
            tolerance and its cost gap below the cost tolerance.
        residual: ``(L,)`` each level's relative KKT residual.
        level_x: ``(L, n)`` each level's solution (zeros where not finite).
        gap: ``(L,)`` each level's relative duality gap: how far its cost may be
            above the optimum given the levels above, over ``1 + cost``.
    """

    x: jax.Array
    status: jax.Array
    num_levels_solved: jax.Array
    level_solved: jax.Array
    converged: jax.Array
    residual: jax.Array
    level_x: jax.Array
    gap: jax.Array


class _Level(NamedTuple):
    costs: tuple
    linear: tuple
    inequalities: tuple
    equalities: tuple


_TERMS = (LeastSquares, Linear, Inequality, Equality)


def _split_level(level, index) -> _Level:
    terms = (level,) if isinstance(level, _TERMS) else tuple(level)
    for t in terms:
        if not isinstance(t, _TERMS):
            raise TypeError(
                f"level {index}: expected LeastSquares, Linear, Inequality or Equality, got {type(t).__name__}"
            )
    pick = lambda cls: tuple(t for t in terms if isinstance(t, cls))
    costs = tuple(t._replace(weight=1.0) if t.weight is None else t for t in pick(LeastSquares))
    return _Level(costs, pick(Linear), pick(Inequality), pick(Equality))


def _concrete(v):
    try:
        return np.asarray(v)
    except Exception:  # a tracer: checked at run time instead
        return None


def _check(levels: list[_Level], inequalities, equalities):
    ns = set()
    for k, lv in enumerate(levels):
        if lv.linear and k != len(levels) - 1:
            raise ConfigurationError(
                f"level {k}: a Linear cost term is allowed on the lowest level only "
                f"(level {len(levels) - 1}); a level is frozen for the levels below through "
                "A x = A x*, which a linear term does not have. Use a LeastSquares term."
            )
        for t in lv.costs:
            m, n = jnp.shape(t.A)
            ns.add(n)
            if jnp.shape(t.b) != (m,):
                raise ShapeError(
                    f"level {k}: LeastSquares b has shape {jnp.shape(t.b)}, A has {m} rows: expected ({m},)"
                )
            wshape = jnp.shape(t.weight)
            if wshape not in ((), (m,)):
                raise ShapeError(f"level {k}: weight has shape {wshape}; expected () or ({m},)")
            w = _concrete(t.weight)
            if w is not None and np.any(w < 0):
                raise ShapeError(f"level {k}: negative weight {w}; weights must be >= 0")
        for t in lv.linear:
            ns.add(jnp.shape(t.c)[0])
    for where, ineqs, eqs in [("global", inequalities, equalities)] + [
        (f"level {k}", lv.inequalities, lv.equalities) for k, lv in enumerate(levels)
    ]:
        for t in ineqs:
            p, n = jnp.shape(t.G)
            ns.add(n)
            if jnp.shape(t.h) != (p,):
                raise ShapeError(f"{where}: Inequality h has shape {jnp.shape(t.h)}; expected ({p},)")
        for t in eqs:
            m, n = jnp.shape(t.C)
            ns.add(n)
            if jnp.shape(t.d) != (m,):
                raise ShapeError(f"{where}: Equality d has shape {jnp.shape(t.d)}; expected ({m},)")
    if len(ns) != 1:
        raise ConfigurationError(
            f"terms disagree on the number of variables n: {sorted(ns)}" if ns else "the hierarchy has no terms"
        )
    return ns.pop()


def _finite(*arrays):
    return jnp.all(jnp.stack([jnp.all(jnp.isfinite(a)) for a in arrays])) if arrays else jnp.bool_(True)


def _clean(a):
    """Non-finite entries to 0, so that no NaN reaches the solver (or its gradients)."""
    return jnp.where(jnp.isfinite(a), a, 0.0)


def _stack(rows, n, dtype):
    return jnp.concatenate(rows, axis=0) if rows else jnp.zeros((0, n), dtype)


def _cat(vs, dtype):
    return jnp.concatenate(vs) if vs else jnp.zeros((0,), dtype)


def _regularize(Q, opts: SolverOptions):
    """Add ``ε`` to the diagonal entries of ``Q`` below ``ε`` (the seed's rule)."""
    diag = jnp.diagonal(Q)
    eps = opts.regularization
    return Q + jnp.diag(jnp.where(diag < eps, eps, 0.0).astype(Q.dtype))


def _normalize_cost(Q, q):
    """Divide a level's cost by ``σ = max(max Q_jj, max |q_j|)``: the argmin is the
    same, the interior point's multipliers become O(1) (constraint rows have unit
    norm), so ``H = Q + Gᵀ diag(z/s) G`` stays factorable, and the proximal
    ``ρ`` is relative to the level's scale. (A saturated 600 N wrench target gave
    NaN without it.)"""
    sigma = jax.lax.stop_gradient(jnp.maximum(jnp.max(jnp.abs(jnp.diagonal(Q))), jnp.max(jnp.abs(q))))
    sigma = jnp.where(jnp.isfinite(sigma) & (sigma > 0), sigma, 1.0)
    return Q / sigma, q / sigma, sigma


def _cost_matrices(lv: _Level, n, dtype):
    """``H = 2 Σ Aᵀ W A``, ``g = −2 Σ Aᵀ W b + Σ c``, and the terms' validity."""
    H = jnp.zeros((n, n), dtype)
    g = jnp.zeros((n,), dtype)
    valid = jnp.bool_(True)
    for t in lv.costs:
        m = t.A.shape[0]
        w = jnp.broadcast_to(t.weight, (m,))
        valid &= jnp.all(w >= 0)
        w = jnp.maximum(w, 0.0)
        H = H + 2.0 * (t.A.T * w) @ t.A
        g = g - 2.0 * t.A.T @ (w * t.b)
    for t in lv.linear:
        g = g + t.c
    return H, g, valid


def _level_cost(lv: _Level, x):
    """The level's cost ``Σ ‖A x − b‖²_W + cᵀx`` at ``x``, in the terms' units."""
    c = jnp.zeros((), jnp.result_type(x))
    for t in lv.costs:
        r = t.A @ x - t.b
        c = c + jnp.sum(jnp.broadcast_to(t.weight, r.shape) * r**2)
    for t in lv.linear:
        c = c + t.c @ x
    return c


def _relative_gap(opts: SolverOptions, lv, Q, q, G, h, sol, sigma, x):
    """How far the level's cost may be above its optimum, relative to
    ``1 + |cost|``: the duality gap of the QP solved
    (:func:`qpjax.solver.qp.duality_gap`, with the proximal ``ρ`` on ``Q``) plus
    ``ρ² zᵀ(Q + ρI)⁻¹z``, what the proximal term can hold the step ``z`` back
    by, scaled back by the cost normalization ``σ``. No allowance
    is made for rounding: where float32 cannot resolve a cost to the tolerance
    (a cost scale of 1e8), the level is not called solved (``docs/solver.md``
    has the measurement behind this choice)."""
    Q_solved = linalg.add_diagonal(Q, opts.proximal)
    gap = duality_gap(Q_solved, q, G, h, sol, opts.proximal)
    return jax.lax.stop_gradient(jnp.abs(sigma * gap) / (1.0 + jnp.abs(_level_cost(lv, x))))


def _solve_level_nullspace(opts: SolverOptions, lv, frozen, glob_ineq, glob_eq, x_prev, n, dtype):
    """Level QP in the step ``x = x_b + P z``, ``P`` the projector onto ``null(F)``.

    ``Q = P H P + P E P + μ (I − P)``: the range part of ``z`` is decoupled (no
    cost term or constraint sees it) and given the curvature ``μ`` of the level's
    costs so that it stays well-conditioned; it does not move ``x``. ``E`` is the
    seed's ``ε`` on the small diagonal entries of ``P H P``.

    ``frozen`` holds the rows to keep at their value at ``x_prev``: the cost rows
    of every level above and the constraint rows frozen as active there. An
    inequality row that ``F`` holds constant (``|G_i P| ≤ rank_tolerance``) is
    dropped from the QP, where it would be a row without an interior; the
    answer is checked against every row in ``x`` afterwards.

    Returns ``(x, residual, gap, valid, z, s)``: ``gap`` from
    :func:`_relative_gap`, ``z, s (p,)`` the QP's duals and slacks of the
    inequality rows (global rows first)."""
    H, g, valid = _cost_matrices(lv, n, dtype)
    F = _stack([e.C for e in glob_eq] + list(frozen) + [e.C for e in lv.equalities], n, dtype)
    rhs = _cat(
        [e.d - e.C @ x_prev for e in glob_eq]
        + [jnp.zeros(A.shape[0], dtype) for A in frozen]
        + [e.d - e.C @ x_prev for e in lv.equalities],
        dtype,
    )
    # unit rows: the rank tolerance is then per row, whatever the scale of each level
    F_norm = jax.lax.stop_gradient(jnp.sqrt(jnp.sum(F * F, axis=1)))
    F_scale = jnp.where(F_norm > 0, 1.0 / jnp.where(F_norm > 0, F_norm, 1.0), 0.0)
    F, rhs = F * F_scale[:, None], rhs * F_scale
    if F.shape[0] == 0:
        x_base, eq_res = x_prev, jnp.zeros((), dtype)
        Q = _regularize(H, opts)
        G_map = None
    else:
        pinv, P = nullspace.decompose(F, opts.rank_tolerance)
        delta = pinv @ rhs
        x_base = x_prev + delta
        eq_res = jnp.max(jnp.abs(F @ delta - rhs) / (1.0 + jnp.abs(rhs)))
        PHP = P @ H @ P
        E = _regularize(PHP, opts) - PHP
        mu = 1.0 + jnp.trace(H) / n
        Q = PHP + P @ E @ P + mu * (jnp.eye(n, dtype=dtype) - P)
        G_map = P
    q = H @ x_base + g
    q = q if G_map is None else P @ q
    Q, q, sigma = _normalize_cost(Q, q)
    ineq = list(glob_ineq) + list(lv.inequalities)
    G_x = _stack([t.G for t in ineq], n, dtype)
    h_x = _cat([t.h for t in ineq], dtype)
    h = h_x - G_x @ x_base
    if G_map is None:
        G = G_x
    else:
        G = G_x @ P
        held = jnp.max(jnp.abs(G), axis=1, initial=0.0) <= opts.rank_tolerance
        G = jnp.where(held[:, None], 0.0, G)
        h = jnp.where(held, 1.0, h)
    C, d = jnp.zeros((0, n), dtype), jnp.zeros((0,), dtype)
    sol = solve_qp(
        Q,
        q,
        G,
        h,
        C,
        d,
        iterations=opts.iterations,
        tolerance=opts.tolerance,
        kappa=opts.kappa,
        proximal=opts.proximal,
        backend=opts.backend,
        rank_tolerance=opts.rank_tolerance,
    )
    x = x_base + (sol.x if G_map is None else P @ sol.x)
    residual = jnp.maximum(kkt_residual(Q, q, G, h, C, d, sol), eq_res)
    residual = jnp.maximum(residual, row_violation(G_x, h_x, x))
    gap = _relative_gap(opts, lv, Q, q, G, h, sol, sigma, x)
    return x, residual, gap, valid, sol.z, sol.s


def _solve_level_band(opts: SolverOptions, lv, frozen, glob_ineq, glob_eq, x_prev, n, dtype):
    H, g, valid = _cost_matrices(lv, n, dtype)
    Q = _regularize(H, opts)
    ineq = list(glob_ineq) + list(lv.inequalities)
    A_up = _stack(list(frozen), n, dtype)
    target = A_up @ x_prev
    band = jnp.full(target.shape, opts.band, dtype)
    G = _stack([t.G for t in ineq] + [A_up, -A_up], n, dtype)
    h = _cat([t.h for t in ineq] + [target + band, band - target], dtype)
    eq = list(glob_eq) + list(lv.equalities)
    C = _stack([e.C for e in eq], n, dtype)
    d = _cat([e.d for e in eq], dtype)
    Q, g, sigma = _normalize_cost(Q, g)
    sol = solve_qp(
        Q,
        g,
        G,
        h,
        C,
        d,
        iterations=opts.iterations,
        tolerance=opts.tolerance,
        kappa=opts.kappa,
        proximal=opts.proximal,
        backend=opts.backend,
        rank_tolerance=opts.rank_tolerance,
    )
    residual = kkt_residual(Q, g, G, h, C, d, sol)
    gap = _relative_gap(opts, lv, Q, g, G, h, sol, sigma, sol.x) if C.shape[0] == 0 else jnp.zeros((), dtype)
    return sol.x, residual, gap, valid, sol.z, sol.s


def _normalize_rows(terms):
    """Scale each constraint row to unit max-norm (the same set, better conditioned)."""
    out = []
    for t in terms:
        M, v = t
        norm = jax.lax.stop_gradient(jnp.max(jnp.abs(M), axis=1))
        scale = jnp.where(norm > 0, 1.0 / jnp.where(norm > 0, norm, 1.0), 1.0)
        out.append(type(t)(M * scale[:, None], v * scale))
    return tuple(out)


def _drop_open_rows(terms):
    """Inequality rows with ``h = +inf`` (no limit) become ``0 x ≤ 1``: always met,
    they never reach the solver's arithmetic."""
    out = []
    for t in terms:
        free = jnp.isposinf(t.h)
        out.append(Inequality(jnp.where(free[:, None], 0.0, t.G), jnp.where(free, 1.0, t.h)))
    return tuple(out)


def _given_rows_violation(terms, x):
    """Largest relative violation at ``x`` of the constraint rows as the user gave
    them (before row scaling), ``Inequality`` rows by
    :func:`qpjax.solver.qp.row_violation`, ``Equality`` rows as two-sided: the
    solver works on rows scaled to unit max-norm, whose relative measure is
    looser for rows of norm below 1."""
    v = jnp.zeros((), x.dtype)
    for t in terms:
        if isinstance(t, Inequality):
            v = jnp.maximum(v, row_violation(t.G, t.h, x))
        else:
            v = jnp.maximum(v, row_violation(jnp.concatenate([t.C, -t.C]), jnp.concatenate([t.d, -t.d]), x))
    return v


def _cleaned_terms(terms):
    return tuple(type(t)(*[_clean(a) for a in t]) for t in terms)


def _active_rows(G, score, n):
    """The global inequality rows frozen for the levels below: up to ``n`` rows
    (no more can be independent) of the highest ``score``, zero rows where the
    score is 0. ``(min(p, n), n)``."""
    k = min(G.shape[0], n)
    top, idx = jax.lax.top_k(jax.lax.stop_gradient(score), k)
    return G[idx] * (top > 0).astype(G.dtype)[:, None]


def _update_active(score, z, s, ok, opts: SolverOptions):
    """Mark the global rows strongly active at a solved level: dual ``z_i`` above
    ``active_tolerance`` and above ``s_i`` (the slack). Strict complementarity
    makes such a row active at *every* optimum of the level, so freezing it as
    an equality changes no level's solution set, and gives the levels below a
    feasible set with a relative interior. The score is the largest dual seen."""
    z, s = jax.lax.stop_gradient(z), jax.lax.stop_gradient(s)
    strong = ok & (z > opts.active_tolerance) & (z > s)
    return jnp.where(strong, jnp.maximum(score, z), score)


@full_precision
def solve_hierarchy(
    levels: Sequence,
    inequalities: Sequence[Inequality] = (),
    equalities: Sequence[Equality] = (),
    options: SolverOptions = SolverOptions(),
    fallback: jax.Array | None = None,
) -> HierarchySolution:
    """Solve a strict hierarchy of weighted least-squares levels.

    Args:
        levels: highest priority first; each level a term or a sequence of terms:
            :class:`LeastSquares` and :class:`Linear` (lowest level only) costs,
            and :class:`Inequality` / :class:`Equality` constraints that hold on
            that level only.
        inequalities, equalities: constraints that hold on every level.
        options: static :class:`SolverOptions`.
        fallback: ``(n,)`` command returned with :attr:`Status.NO_SOLUTION`
            (default zeros).

    Returns:
        :class:`HierarchySolution`. Never NaN: a level whose inputs are not
        finite, whose weights are negative, whose QP did not reach the status
        tolerance (every row of its KKT conditions, and every constraint row in
        ``x`` as given and as scaled, relative to its own size:
        :func:`qpjax.solver.qp.kkt_residual`), or whose duality gap leaves its
        cost more than the cost tolerance above the optimum
        (:func:`qpjax.solver.qp.duality_gap`) is not solved. An inequality
        bound ``h_i = +inf`` means no constraint (the row is dropped); ``−inf``
        or NaN in any input is invalid.

    Every array may carry batch axes through ``jax.vmap``; the structure (number
    of levels, term types, shapes) is static, every value is traced.
    """
    if isinstance(levels, _TERMS):
        levels = [levels]
    split = [_split_level(lv, k) for k, lv in enumerate(levels)]
    if not split:
        raise ConfigurationError("solve_hierarchy needs at least one level")
    inequalities, equalities = tuple(inequalities), tuple(equalities)
    for t in inequalities + equalities:
        if not isinstance(t, (Inequality, Equality)):
            raise TypeError(f"global constraints must be Inequality or Equality, got {type(t).__name__}")
    n = _check(split, inequalities, equalities)
    arrays = [a for lv in split for t in lv.costs + lv.linear + lv.inequalities + lv.equalities for a in t] + [
        a for t in inequalities + equalities for a in t
    ]
    dtype = jnp.result_type(*arrays, jnp.float32)
    if not jnp.issubdtype(dtype, jnp.floating):
        dtype = jnp.float32
    opts = options.resolved(dtype)
    cast = lambda terms: tuple(type(t)(*[jnp.asarray(a, dtype) for a in t]) for t in terms)

    glob_ineq, glob_eq = _drop_open_rows(cast(inequalities)), cast(equalities)
    glob_ok = _finite(*[a for t in glob_ineq + glob_eq for a in t])
    glob_given = _cleaned_terms(glob_ineq + glob_eq)  # the rows as given, for the feasibility check
    glob_ineq, glob_eq = _normalize_rows(_cleaned_terms(glob_ineq)), _normalize_rows(_cleaned_terms(glob_eq))
    solve_level = _solve_level_nullspace if opts.method == "nullspace" else _solve_level_band

    fallback = jnp.zeros((n,), dtype) if fallback is None else _clean(jnp.asarray(fallback, dtype))
    x_prev = jnp.zeros((n,), dtype)
    frozen: list[jax.Array] = []
    G_glob = _stack([t.G for t in glob_ineq], n, dtype)
    active_score = jnp.zeros((G_glob.shape[0],), dtype)
    freeze_active = opts.method == "nullspace" and opts.freeze_active and G_glob.shape[0] > 0
    level_x, solved, converged, residuals, gaps = [], [], [], [], []
    for lv in split:
        lv = _Level(*(cast(group) for group in lv))
        lv = lv._replace(inequalities=_drop_open_rows(lv.inequalities))
        level_ok = glob_ok & _finite(*[a for grp in lv for t in grp for a in t])
        lv = _Level(*(_cleaned_terms(group) for group in lv))
        given = glob_given + lv.inequalities + lv.equalities
        lv = lv._replace(inequalities=_normalize_rows(lv.inequalities), equalities=_normalize_rows(lv.equalities))
        held = frozen + ([_active_rows(G_glob, active_score, n)] if freeze_active else [])
        x, residual, gap, valid, z, s = solve_level(opts, lv, held, glob_ineq, glob_eq, x_prev, n, dtype)
        residual = jnp.maximum(residual, _given_rows_violation(given, x))
        conv = (residual <= opts.status_tolerance) & (gap <= opts.cost_tolerance)
        ok = level_ok & valid & conv & jnp.all(jnp.isfinite(x))
        x = jnp.where(ok, x, x_prev)
        x = jnp.where(jnp.isfinite(x), x, 0.0)
        level_x.append(x)
        solved.append(ok)
        converged.append(conv & jnp.isfinite(residual))
        residuals.append(jnp.where(jnp.isfinite(residual), residual, jnp.inf))
        gaps.append(jnp.where(jnp.isfinite(gap), gap, jnp.inf))
        x_prev = x
        frozen.extend(t.A for t in lv.costs)
        if freeze_active:
            p = G_glob.shape[0]
            active_score = _update_active(active_score, z[:p], s[:p], ok, opts)

    solved = jnp.stack(solved)
    num_levels_solved = jnp.sum(jnp.cumprod(solved.astype(jnp.int32))).astype(jnp.int32)
    x_out = fallback
    for k, xk in enumerate(level_x):
        x_out = jnp.where(num_levels_solved > k, xk, x_out)
    status = jnp.where(
        num_levels_solved == len(split),
        Status.SOLUTION_FOUND,
        jnp.where(num_levels_solved > 0, Status.PARTIAL_SOLUTION_FOUND, Status.NO_SOLUTION),
    ).astype(jnp.int32)
    return HierarchySolution(
        x_out,
        status,
        num_levels_solved,
        solved,
        jnp.stack(converged),
        jnp.stack(residuals),
        jnp.stack(level_x),
        jnp.stack(gaps),
    )


def level_costs(levels: Sequence, x: jax.Array) -> jax.Array:
    """``(L,)`` each level's cost ``Σ ‖A x − b‖²_W + cᵀx`` at ``x`` (no regularization)."""
    if isinstance(levels, _TERMS):
        levels = [levels]
    return jnp.stack([_level_cost(_split_level(lv, k), x) for k, lv in enumerate(levels)])


def levels_by_priority(prioritized: Sequence[tuple[int, Any]]) -> list[list]:
    """Group ``(priority, term)`` pairs into levels, highest priority (lowest
    value) first. Gaps are allowed: priorities 0, 1, 10, 50 give four levels.
    Terms keep their given order within a level."""
    groups: dict[int, list] = {}
    for priority, term in prioritized:
        if isinstance(priority, bool) or not isinstance(priority, (int, np.integer)) or priority < 0:
            raise ConfigurationError(f"priority must be an int >= 0, got {priority!r}")
        groups.setdefault(int(priority), []).append(term)
    return [groups[p] for p in sorted(groups)]
