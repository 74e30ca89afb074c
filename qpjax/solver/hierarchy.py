"""The mixed-priority hierarchy: levels of weighted tasks, solved in order.

Level ``k`` (0 is the highest), given the solution ``x*_{k−1}`` of the level above,

    x*_k = argmin_x  Σ_{i ∈ k} ‖A_i x − b_i‖²_{W_i}  (+ cᵀx on the lowest level)
           s.t.      G x ≤ h,  C x = d                      (global: every level)
                     G_k x ≤ h_k,  C_k x = d_k              (level k only)
                     A_j x = A_j x*_{k−1}   for every least-squares term j above k

(regularised as the seed does: ``ε`` on the diagonal entries of its Hessian
below ``ε``), and the answer is ``x*`` of the last level solved. The loop over
levels is a Python loop over static structure: it unrolls into one jitted
function. How one level is solved and certified: :mod:`qpjax.solver.level`.

Keeping what the levels above achieved (``SolverOptions.method``):

* ``"nullspace"``: ``x = x_E + w`` with ``w`` in the null space of the task rows
  above and the equalities (:mod:`qpjax.solver.nullspace`): the level QP has
  inequalities only, redundant rows cost nothing, and the values above hold to
  the rank tolerance.
* ``"band"``: ``|A_j x − A_j x*_{k−1}| ≤ band`` as inequalities; equalities go to
  the solver as they are.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from qpjax.errors import ArgumentTypeError, ConfigurationError, ShapeError
from qpjax.solver.level import Level, level_cost, solve_level_band, solve_level_nullspace, stack
from qpjax.solver.level import held_rows as _held_rows
from qpjax.solver.linalg import full_precision, mv
from qpjax.solver.options import SolverOptions
from qpjax.solver.qp import row_violation
from qpjax.solver.status import Status
from qpjax.solver.terms import Equality, Inequality, LeastSquares, Linear


class HierarchySolution(NamedTuple):
    """Result of :func:`solve_hierarchy` (leading batch axes under ``vmap``).

    Attributes:
        x: ``(n,)`` the command: the solution of the last level solved; where no
            level is solved, level 0's uncertified iterate if it meets every
            constraint row (``uncertified``), else the fallback.
        status: ``int32`` :class:`qpjax.Status`.
        num_levels_solved: ``int32``, consecutive levels solved from the top.
        level_solved: ``(L,) bool``, each level on its own (a level below a failed
            one is computed from the last good solution).
        converged: ``(L,) bool``, each level's KKT residual below the status
            tolerance and its cost gap below the cost tolerance.
        residual: ``(L,)`` each level's relative KKT residual in its problem as
            posed (every inequality an inequality).
        level_x: ``(L, n)`` each level's solution (zeros where not finite).
        gap: ``(L,)`` each level's relative duality gap: how far its cost may be
            above the optimum given the levels above, over ``1 + cost``.
        task_error: ``(L,)`` what each level achieved at ``x``: the residual norm
            ``sqrt(Σ w r² / max w)`` of its rows ``r = A x − b``, in their units.
        uncertified: ``x`` is level 0's iterate, not certified (status
            ``NO_SOLUTION``) but within every constraint row: safe to send.
        refined: ``(L,) bool``, each level's answer came from the active-set
            refinement (:mod:`qpjax.solver.active_set`).
    """

    x: jax.Array
    status: jax.Array
    num_levels_solved: jax.Array
    level_solved: jax.Array
    converged: jax.Array
    residual: jax.Array
    level_x: jax.Array
    gap: jax.Array
    task_error: jax.Array
    uncertified: jax.Array
    refined: jax.Array


_TERMS = (LeastSquares, Linear, Inequality, Equality)


def _split_level(level, index) -> Level:
    terms = (level,) if isinstance(level, _TERMS) else tuple(level)
    for t in terms:
        if not isinstance(t, _TERMS):
            raise ArgumentTypeError(
                f"level {index}: expected LeastSquares, Linear, Inequality or Equality, got {type(t).__name__}"
            )
    pick = lambda cls: tuple(t for t in terms if isinstance(t, cls))
    costs = tuple(t._replace(weight=1.0) if t.weight is None else t for t in pick(LeastSquares))
    return Level(costs, pick(Linear), pick(Inequality), pick(Equality))


def _concrete(v):
    try:
        return np.asarray(v)
    except Exception:  # a tracer: checked at run time instead
        return None


def _check(levels: list[Level], inequalities, equalities):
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


def _update_score(score, z, slack, h, ok, opts: SolverOptions):
    """The held-row score after a solved level: the global rows strongly active
    there (multiplier above ``active_multiplier`` and above the slack, in the
    problem as posed) get the largest multiplier seen; a row the level's answer
    left (slack above ``√eps (1 + |h|)``) is no longer held."""
    strong = ok & (z > opts.active_multiplier) & (z > slack)
    score = jnp.where(strong, jnp.maximum(score, z), score)
    left = slack > jnp.sqrt(jnp.finfo(slack.dtype).eps) * (1.0 + jnp.abs(h))
    return jnp.where(ok & left, 0.0, score)


def _task_error(lv: Level, x):
    """``sqrt(Σ w r² / max w)`` over the level's least-squares rows at ``x``: the
    residual norm of its rows in their own units, relative to its most weighted
    row (0 for a level of zero weights)."""
    num = jnp.zeros((), x.dtype)
    w_max = jnp.zeros((), x.dtype)
    for t in lv.costs:
        r = mv(t.A, x) - t.b
        w = jnp.broadcast_to(t.weight, r.shape)
        num = num + jnp.sum(w * r**2)
        w_max = jnp.maximum(w_max, jnp.max(w, initial=0.0))
    return jnp.sqrt(jnp.maximum(num, 0.0) / jnp.where(w_max > 0, w_max, 1.0))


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
    split, glob, n, dtype = _prepare(levels, inequalities, equalities)
    opts = options.resolved(dtype)
    outcomes = _solve_levels(split, glob, n, dtype, opts)
    fallback = jnp.zeros((n,), dtype) if fallback is None else _clean(jnp.asarray(fallback, dtype))
    return _assemble(outcomes, fallback)


class _Globals(NamedTuple):
    """The global constraints, cleaned: ``given`` as the user wrote them (the
    feasibility check), ``ineq`` / ``eq`` with unit-norm rows (the solver's),
    ``ok`` whether every entry was finite."""

    given: tuple
    ineq: tuple
    eq: tuple
    ok: jax.Array


class _LevelOutcome(NamedTuple):
    """One level's answer as :func:`_assemble` needs it."""

    level: Level  # cleaned, rows normalized
    x: jax.Array  # its solution where solved, else the point handed down
    solved: jax.Array
    converged: jax.Array
    residual: jax.Array
    gap: jax.Array
    refined: jax.Array
    uncertified: jax.Array | None  # level 0 only: its iterate, safe to send though not certified
    x_uncertified: jax.Array | None


def _prepare(levels, inequalities, equalities):
    """Stage 1: the levels split into term groups, the inputs checked, the common
    dtype; the global constraints cast and cleaned (:class:`_Globals`)."""
    if isinstance(levels, _TERMS):
        levels = [levels]
    split = [_split_level(lv, k) for k, lv in enumerate(levels)]
    if not split:
        raise ConfigurationError("solve_hierarchy needs at least one level")
    inequalities, equalities = tuple(inequalities), tuple(equalities)
    for t in inequalities + equalities:
        if not isinstance(t, (Inequality, Equality)):
            raise ArgumentTypeError(f"global constraints must be Inequality or Equality, got {type(t).__name__}")
    n = _check(split, inequalities, equalities)
    arrays = [a for lv in split for t in lv.costs + lv.linear + lv.inequalities + lv.equalities for a in t] + [
        a for t in inequalities + equalities for a in t
    ]
    dtype = jnp.result_type(*arrays, jnp.float32)
    if not jnp.issubdtype(dtype, jnp.floating):
        dtype = jnp.float32
    glob_ineq, glob_eq = _drop_open_rows(_cast(inequalities, dtype)), _cast(equalities, dtype)
    glob = _Globals(
        _cleaned_terms(glob_ineq + glob_eq),
        _normalize_rows(_cleaned_terms(glob_ineq)),
        _normalize_rows(_cleaned_terms(glob_eq)),
        _finite(*[a for t in glob_ineq + glob_eq for a in t]),
    )
    return split, glob, n, dtype


def _cast(terms, dtype):
    return tuple(type(t)(*[jnp.asarray(a, dtype) for a in t]) for t in terms)


def _solve_levels(split, glob: _Globals, n, dtype, opts: SolverOptions) -> list[_LevelOutcome]:
    """Stage 2: the levels in order (a Python loop over static structure), each
    solved in the set the levels above left it (:mod:`qpjax.solver.level`) and
    judged: solved where its inputs are finite, its certificate passes and every
    row as given holds in its answer; a level not solved hands down the point it
    was given."""
    solve_level = solve_level_nullspace if opts.method == "nullspace" else solve_level_band
    x_prev = jnp.zeros((n,), dtype)
    task_rows: list[jax.Array] = []
    G_glob = stack([t.G for t in glob.ineq], n, dtype)
    h_glob = jnp.concatenate([t.h for t in glob.ineq]) if glob.ineq else jnp.zeros((0,), dtype)
    p_glob = G_glob.shape[0]
    score = jnp.zeros((p_glob,), dtype)
    hold_active = opts.method == "nullspace" and opts.freeze_active and p_glob > 0
    outcomes = []
    for k, lv in enumerate(split):
        lv = Level(*(_cast(group, dtype) for group in lv))
        lv = lv._replace(inequalities=_drop_open_rows(lv.inequalities))
        level_ok = glob.ok & _finite(*[a for grp in lv for t in grp for a in t])
        lv = Level(*(_cleaned_terms(group) for group in lv))
        given = glob.given + lv.inequalities + lv.equalities
        lv = lv._replace(inequalities=_normalize_rows(lv.inequalities), equalities=_normalize_rows(lv.equalities))
        held = _held_rows(G_glob, score, n) if hold_active and k > 0 else None
        res = solve_level(opts, lv, task_rows, held, glob.ineq, glob.eq, x_prev, n, dtype)
        violation = _given_rows_violation(given, res.x)
        residual = jnp.maximum(res.residual, violation)
        conv = (residual <= opts.status_tolerance) & (res.gap <= opts.cost_tolerance)
        finite = jnp.all(jnp.isfinite(res.x))
        ok = level_ok & res.valid & conv & finite
        uncertified = x_uncertified = None
        if k == 0:
            # not certified, but within every constraint row: a command safe to send
            uncertified = ~ok & level_ok & res.valid & finite & (violation <= opts.status_tolerance)
            x_uncertified = jnp.where(finite, res.x, 0.0)
        x = jnp.where(ok, res.x, x_prev)
        x = jnp.where(jnp.isfinite(x), x, 0.0)
        outcomes.append(
            _LevelOutcome(
                lv,
                x,
                ok,
                conv & jnp.isfinite(residual),
                jnp.where(jnp.isfinite(residual), residual, jnp.inf),
                jnp.where(jnp.isfinite(res.gap), res.gap, jnp.inf),
                res.refined & ok,
                uncertified,
                x_uncertified,
            )
        )
        x_prev = x
        task_rows.extend(t.A for t in lv.costs)
        if hold_active:
            score = _update_score(score, res.z[:p_glob], res.slack[:p_glob], h_glob, ok, opts)
    return outcomes


def _assemble(outcomes: list[_LevelOutcome], fallback: jax.Array) -> HierarchySolution:
    """Stage 3: the command (the last of the consecutive solved levels from the
    top; else level 0's uncertified iterate where it is safe, else the
    fallback), the status and each level's task error at the command."""
    solved = jnp.stack([o.solved for o in outcomes])
    num_levels_solved = jnp.sum(jnp.cumprod(solved.astype(jnp.int32))).astype(jnp.int32)
    uncertified = (num_levels_solved == 0) & outcomes[0].uncertified
    x_out = jnp.where(uncertified, outcomes[0].x_uncertified, fallback)
    for k, o in enumerate(outcomes):
        x_out = jnp.where(num_levels_solved > k, o.x, x_out)
    status = jnp.where(
        num_levels_solved == len(outcomes),
        Status.SOLUTION_FOUND,
        jnp.where(num_levels_solved > 0, Status.PARTIAL_SOLUTION_FOUND, Status.NO_SOLUTION),
    ).astype(jnp.int32)
    task_error = jnp.stack([_task_error(o.level, x_out) for o in outcomes])
    return HierarchySolution(
        x_out,
        status,
        num_levels_solved,
        solved,
        jnp.stack([o.converged for o in outcomes]),
        jnp.stack([o.residual for o in outcomes]),
        jnp.stack([o.x for o in outcomes]),
        jnp.stack([o.gap for o in outcomes]),
        jax.lax.stop_gradient(jnp.where(jnp.isfinite(task_error), task_error, jnp.inf)),
        uncertified,
        jnp.stack([o.refined for o in outcomes]),
    )


def level_costs(levels: Sequence, x: jax.Array) -> jax.Array:
    """``(L,)`` each level's cost ``Σ ‖A x − b‖²_W + cᵀx`` at ``x`` (no regularization)."""
    if isinstance(levels, _TERMS):
        levels = [levels]
    return jnp.stack([level_cost(_split_level(lv, k), x) for k, lv in enumerate(levels)])


def level_task_errors(levels: Sequence, x: jax.Array) -> jax.Array:
    """``(L,)`` each level's task error at ``x``, as :attr:`HierarchySolution.task_error`
    measures it (non-finite entries of the levels' data count as 0, as the
    solver sees them)."""
    if isinstance(levels, _TERMS):
        levels = [levels]
    split = [Level(*(_cleaned_terms(group) for group in _split_level(lv, k))) for k, lv in enumerate(levels)]
    e = jnp.stack([_task_error(lv, _clean(x)) for lv in split])
    return jax.lax.stop_gradient(jnp.where(jnp.isfinite(e), e, jnp.inf))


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
