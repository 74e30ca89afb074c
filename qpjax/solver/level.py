"""One level of the hierarchy: its QP, solved and certified.

Level ``k`` given the point ``x_prev`` that the level above handed down is

    minimize   f_k(x) = Σ_i ‖A_i x − b_i‖²_{W_i} (+ cᵀx)
    subject to G x ≤ h   (global rows and level k's own)
               E x = e   (global and level-k equalities, and A_j x = A_j x_prev
                          for every least-squares row j of every level above)

(``docs/design.md`` §1). With ``method="nullspace"`` it is solved in three steps:

1. **Interior point on the held problem.** ``x = x_b + P u`` with ``P`` the
   projector onto the null space of ``E`` and of the *held* rows: global
   inequality rows that were strongly active above (``SolverOptions.freeze_active``),
   held at their value at ``x_prev``. Holding them gives a saturated hierarchy a
   feasible set with an interior, which a float32 interior point needs; it is
   a guess about the level's optimum, never part of the problem.
2. **Active-set refinement on the problem as posed** (:mod:`qpjax.solver.active_set`),
   in ``x = x_E + w`` with ``w`` in the null space of ``E`` alone and every
   inequality row an inequality: from the rows active at the interior point
   and the held rows, a held row whose multiplier is negative (the level wants
   to leave it) is released.
3. **Certificate of the problem as posed**, for each candidate (the refined
   point and the interior point, whose held rows get their least-squares
   multipliers): every KKT row against its own data
   (:func:`qpjax.solver.qp.kkt_residual`) and the duality gap
   (:func:`qpjax.solver.qp.duality_gap`) with every multiplier of an
   inequality ``≥ 0``. The first candidate that passes is the level's answer.

A level whose cost is identically zero (every weight 0, or every row switched
off) keeps ``x_E``, the point handed down moved onto its equalities, where that
meets every row: it is solved by the levels above's answer, as if it were
absent.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import NamedTuple

import jax
import jax.numpy as jnp
from jax.typing import DTypeLike

from qpjax.solver import active_set, certificate, linalg, nullspace
from qpjax.solver.linalg import mm, mtv, mv, vv
from qpjax.solver.options import SolverOptions
from qpjax.solver.qp import QPSolution, duality_gap, kkt_residual, row_violation, solve_qp
from qpjax.solver.terms import Equality, Inequality

# primal active-set steps from the interior point's answer: a level with held
# rows may have to release some, one step each; a level without only corrects
# the interior point's active set (float32, 1024 Panda states: at 2 steps one
# 2-level state's level 0 and two 3-level states were left one step short; with
# far targets, at 6 held steps two 3-level orientation levels were)
REFINE_ITERATIONS = 8
REFINE_ITERATIONS_UNHELD = 3


class Level(NamedTuple):
    """A level's terms after splitting: costs, linear terms, local constraints."""

    costs: tuple
    linear: tuple
    inequalities: tuple
    equalities: tuple


class LevelResult(NamedTuple):
    """What a level solve returns.

    Attributes:
        x: ``(n,)`` the level's answer.
        residual: its relative KKT residual in the problem as posed.
        gap: its relative duality gap (cost above the optimum over ``1 + cost``).
        valid: the level's weights are nonnegative.
        z: ``(p,)`` the multipliers of the inequality rows (global first), in the
            level's normalised units (rows of unit max-norm).
        slack: ``(p,)`` ``h − G x`` of those rows, likewise.
        refined: the answer is the active-set refinement's.
    """

    x: jax.Array
    residual: jax.Array
    gap: jax.Array
    valid: jax.Array
    z: jax.Array
    slack: jax.Array
    refined: jax.Array


def stack(rows: Sequence[jax.Array], n: int, dtype: DTypeLike) -> jax.Array:
    return jnp.concatenate(rows, axis=0) if rows else jnp.zeros((0, n), dtype)


def cat(vs: Sequence[jax.Array], dtype: DTypeLike) -> jax.Array:
    return jnp.concatenate(vs) if vs else jnp.zeros((0,), dtype)


def cost_matrices(lv: Level, n: int, dtype: DTypeLike) -> tuple[jax.Array, jax.Array, jax.Array]:
    """``H = 2 Σ Aᵀ W A``, ``g = −2 Σ Aᵀ W b + Σ c``, and the terms' validity."""
    H = jnp.zeros((n, n), dtype)
    g = jnp.zeros((n,), dtype)
    valid = jnp.bool_(True)
    for t in lv.costs:
        m = t.A.shape[0]
        w = jnp.broadcast_to(t.weight, (m,))
        valid &= jnp.all(w >= 0)
        w = jnp.maximum(w, 0.0)
        H = H + 2.0 * mm(t.A.T * w, t.A)
        g = g - 2.0 * mtv(t.A, w * t.b)
    for t in lv.linear:
        g = g + t.c
    return H, g, valid


def level_cost(lv: Level, x: jax.Array) -> jax.Array:
    """The level's cost ``Σ ‖A x − b‖²_W + cᵀx`` at ``x``, in the terms' units."""
    c = jnp.zeros((), jnp.result_type(x))
    for t in lv.costs:
        r = mv(t.A, x) - t.b
        c = c + jnp.sum(jnp.broadcast_to(t.weight, r.shape) * r**2)
    for t in lv.linear:
        c = c + vv(t.c, x)
    return c


def regularize(Q: jax.Array, opts: SolverOptions) -> jax.Array:
    """Add ``ε`` to the diagonal entries of ``Q`` below ``ε`` (the seed's rule)."""
    diag = jnp.diagonal(Q)
    eps = opts.regularization
    return Q + jnp.diag(jnp.where(diag < eps, eps, 0.0).astype(Q.dtype))


def normalize_cost(Q: jax.Array, q: jax.Array) -> tuple[jax.Array, jax.Array, jax.Array]:
    """Divide a level's cost by ``σ = max(max Q_jj, max |q_j|)``: the argmin is the
    same, the interior point's multipliers become O(1) (constraint rows have unit
    norm), so ``H = Q + Gᵀ diag(z/s) G`` stays factorable, and the proximal
    ``ρ`` is relative to the level's scale."""
    sigma = jax.lax.stop_gradient(jnp.maximum(jnp.max(jnp.abs(jnp.diagonal(Q))), jnp.max(jnp.abs(q))))
    sigma = jnp.where(jnp.isfinite(sigma) & (sigma > 0), sigma, 1.0)
    return Q / sigma, q / sigma, sigma


def unit_rows(F: jax.Array, rhs: jax.Array) -> tuple[jax.Array, jax.Array, jax.Array]:
    """Rows of ``F`` (and ``rhs``) scaled to unit 2-norm (zero rows stay zero):
    the rank tolerance is then per row, whatever the scale of each level.
    Returns ``(F, rhs, scale)``."""
    norm = jax.lax.stop_gradient(jnp.sqrt(jnp.sum(F * F, axis=1)))
    scale = jnp.where(norm > 0, 1.0 / jnp.where(norm > 0, norm, 1.0), 0.0)
    return F * scale[:, None], rhs * scale, scale


def reduced_cost(
    H: jax.Array, g: jax.Array, P: jax.Array | None, x_base: jax.Array, opts: SolverOptions, n: int
) -> tuple[jax.Array, jax.Array, jax.Array]:
    """The cost in the step ``x = x_base + P u``: ``Q = P H P + P E P + μ (I − P)``
    (``E`` the seed's ``ε`` on the small diagonal entries of ``P H P``; the range
    part of ``u`` is decoupled, given the curvature ``μ`` of the level's costs,
    and does not move ``x``), ``q = P (H x_base + g)``. Returns ``(Q, q, PEP)``:
    the regularisation apart, for the certificate."""
    if P is None:
        Q = regularize(H, opts)
        return Q, mv(H, x_base) + g, Q - H
    PHP = mm(mm(P, H), P)
    PEP = mm(mm(P, regularize(PHP, opts) - PHP), P)
    mu = 1.0 + jnp.trace(H) / n
    return PHP + PEP + mu * (jnp.eye(n, dtype=H.dtype) - P), mv(P, mv(H, x_base) + g), PEP


def reduced_rows(G_x: jax.Array, h_x: jax.Array, P: jax.Array | None, x_base: jax.Array) -> tuple[jax.Array, jax.Array]:
    """The rows ``G x ≤ h`` in ``u`` for the interior point: ``G_x P u ≤ h_x − G_x x_base``
    as they are (a short row pulls the start as little as it weighs). A row
    that the null space holds constant to rounding (``‖G_i P‖ ≤ √eps``, as
    :func:`posed_rows` decides) is ``0 u ≤ 1``; the answer is checked against
    it in ``x``."""
    h = h_x - mv(G_x, x_base)
    if P is None:
        return G_x, h
    G = mm(G_x, P)
    held = jnp.sqrt(jnp.sum(G * G, axis=1)) <= jnp.sqrt(jnp.finfo(G.dtype).eps)
    return jnp.where(held[:, None], 0.0, G), jnp.where(held, 1.0, h)


def posed_rows(
    G_x: jax.Array, h_x: jax.Array, P: jax.Array | None, x_base: jax.Array
) -> tuple[jax.Array, jax.Array, jax.Array]:
    """The rows ``G x ≤ h`` in ``w = x − x_base``, ``w`` in the range of ``P``:
    ``(G_x P) w ≤ h_x − G_x x_base``, each row scaled to unit 2-norm, so that a
    row nearly along the equalities (``‖G_i P‖`` small, yet moved by a long
    step in the null space) weighs in the working set's rank decisions as
    any other. A row that the null space holds constant to rounding
    (``‖G_i P‖ ≤ √eps``) is ``0 w ≤ 1``. Returns ``(G, h, scale)``: a
    multiplier ``z`` of the scaled row is ``scale · z`` of the row as given."""
    h = h_x - mv(G_x, x_base)
    G = G_x if P is None else mm(G_x, P)
    norm = jax.lax.stop_gradient(jnp.sqrt(jnp.sum(G * G, axis=1)))
    keep = norm > jnp.sqrt(jnp.finfo(G.dtype).eps)
    scale = jnp.where(keep, 1.0 / jnp.where(keep, norm, 1.0), 0.0)
    G = G * scale[:, None]
    if P is not None:
        # projected again: the rounding of P, which the scaling magnified for a
        # short row, would otherwise leave the row a component across null(P)
        G = mm(G, P)
    return G, jnp.where(keep, h * scale, 1.0), scale


def relative_gap(lv: Level, gap: jax.Array, sigma: jax.Array, x: jax.Array) -> jax.Array:
    """A gap in the level's normalised units as a fraction of ``1 + |cost|``."""
    return jax.lax.stop_gradient(jnp.abs(sigma * gap) / (1.0 + jnp.abs(level_cost(lv, x))))


class _Posed(NamedTuple):
    """The level's QP as posed, in ``w = x − x_E`` (normalised): ``Q`` with the
    proximal and regularisation ``R`` (the task's curvature is ``Q − R``), its
    Cholesky factor ``L``, ``q``, the rows ``G w ≤ h``, and the box
    ``lo ≤ x ≤ hi`` of the rows with one nonzero entry."""

    Q: jax.Array
    R: jax.Array
    L: jax.Array
    q: jax.Array
    G: jax.Array
    h: jax.Array
    lo: jax.Array
    hi: jax.Array


def _certify(opts: SolverOptions, posed: _Posed, lv, sigma, x_E, x, z):
    """``(residual, gap)`` of the point ``x`` with multipliers ``z ≥ 0`` (clipped)
    in the problem as posed: the row-by-row KKT residual and the relative
    bound of :func:`qpjax.solver.certificate.gap_bound`."""
    w = x - x_E
    z = jnp.maximum(z, 0.0)
    slack = posed.h - mv(posed.G, w)
    sol = QPSolution(w, slack, z, jnp.zeros((0,), w.dtype))
    empty_C, empty_d = jnp.zeros((0, w.shape[0]), w.dtype), jnp.zeros((0,), w.dtype)
    residual = kkt_residual(posed.Q, posed.q, posed.G, posed.h, empty_C, empty_d, sol)
    gap = certificate.gap_bound(
        posed.Q, posed.R, posed.L, posed.q, posed.G, posed.h, w, slack, z, posed.lo, posed.hi, x
    )
    return residual, relative_gap(lv, gap, sigma, x)


def held_rows(G_glob: jax.Array, score: jax.Array, n: int) -> tuple[jax.Array, jax.Array, jax.Array]:
    """The global inequality rows held for a level: up to ``n`` rows (no more can
    be independent) of the highest ``score``, zero rows where the score is 0.
    Returns ``(rows (k, n), idx (k,), chosen (k,))``, ``k = min(p, n)``."""
    k = min(G_glob.shape[0], n)
    top, idx = jax.lax.top_k(jax.lax.stop_gradient(score), k)
    chosen = (top > 0).astype(G_glob.dtype)
    return G_glob[idx] * chosen[:, None], idx, chosen


def _solve_qp(opts: SolverOptions, Q, q, G, h, C, d):
    """The level QP ``min ½xᵀQx + qᵀx, Gx ≤ h, Cx = d`` by ``opts``' backend and settings."""
    return solve_qp(
        Q,
        q,
        G,
        h,
        C,
        d,
        iterations=opts.iterations,
        tolerance=opts.stop_tolerance,
        kappa=opts.kappa,
        proximal=opts.proximal,
        backend=opts.backend,
        rank_tolerance=opts.rank_tolerance,
    )


def solve_level_nullspace(
    opts: SolverOptions,
    lv: Level,
    task_rows: Sequence[jax.Array],
    held: tuple[jax.Array, jax.Array, jax.Array] | None,
    glob_ineq: Sequence[Inequality],
    glob_eq: Sequence[Equality],
    x_prev: jax.Array,
    n: int,
    dtype: DTypeLike,
) -> LevelResult:
    """Solve and certify one level (module docstring).

    Args:
        task_rows: the ``A`` of every least-squares term above, held at ``x_prev``.
        held: ``(rows, idx, chosen)`` of :func:`held_rows`, or None.
        glob_ineq, glob_eq: the global constraints (rows of unit max-norm).
    """
    H, g, valid = cost_matrices(lv, n, dtype)
    idle = jnp.all(H == 0) & jnp.all(g == 0)
    E = stack([e.C for e in glob_eq] + list(task_rows) + [e.C for e in lv.equalities], n, dtype)
    rhs = cat(
        [e.d - mv(e.C, x_prev) for e in glob_eq]
        + [jnp.zeros(A.shape[0], dtype) for A in task_rows]
        + [e.d - mv(e.C, x_prev) for e in lv.equalities],
        dtype,
    )
    E, rhs, _ = unit_rows(E, rhs)
    if E.shape[0] == 0:
        P_E, x_E, eq_res = None, x_prev, jnp.zeros((), dtype)
    else:
        pinv, P_E = nullspace.decompose(E, opts.rank_tolerance)
        delta = mv(pinv, rhs)
        x_E = x_prev + delta
        eq_res = jnp.max(jnp.abs(mv(E, delta) - rhs) / (1.0 + jnp.abs(rhs)))
    ineq = list(glob_ineq) + list(lv.inequalities)
    G_x = stack([t.G for t in ineq], n, dtype)
    h_x = cat([t.h for t in ineq], dtype)
    if task_rows:
        # a global row the level above met only to its tolerance stays met to that
        # tolerance: the levels below cannot undo what it achieved
        p_glob = sum(t.h.shape[0] for t in glob_ineq)
        h_glob = h_x[:p_glob]
        met = h_glob + jax.lax.stop_gradient(jnp.maximum(mv(G_x[:p_glob], x_prev) - h_glob, 0.0))
        h_x = jnp.concatenate([met, h_x[p_glob:]])

    # 1. the interior point on the problem with the held rows
    P, x_b = P_E, x_E
    if held is not None:
        rows, idx, chosen = held
        K = rows if P_E is None else mm(rows, P_E)
        K, t, k_scale = unit_rows(K, mv(rows, x_prev - x_E))
        pinv_K, P_K = nullspace.decompose(K, opts.rank_tolerance)
        P = P_K if P_E is None else P_E + P_K - jnp.eye(n, dtype=dtype)
        x_b = x_E + mv(pinv_K, t)
    Q_F, q_F, _ = reduced_cost(H, g, P, x_b, opts, n)
    Q_F, q_F, sigma = normalize_cost(Q_F, q_F)
    G_F, h_F = reduced_rows(G_x, h_x, P, x_b)
    sol = _solve_qp(opts, Q_F, q_F, G_F, h_F, jnp.zeros((0, n), dtype), jnp.zeros((0,), dtype))
    x_ipm = x_b + (sol.x if P is None else mv(P, sol.x))

    # the problem as posed, in w = x − x_E
    Q_E, q_E, R_E = reduced_cost(H, g, P_E, x_E, opts, n)
    Q_E = linalg.add_diagonal(Q_E / sigma, opts.proximal)
    q_E = q_E / sigma
    R_E = jax.lax.stop_gradient(linalg.add_diagonal(R_E / sigma, opts.proximal))
    G_E, h_E, s_E = posed_rows(G_x, h_x, P_E, x_E)
    to_posed = lambda z: jnp.where(s_E > 0, z / jnp.where(s_E > 0, s_E, 1.0), 0.0)
    lo, hi = certificate.box_of_rows(jax.lax.stop_gradient(G_x), jax.lax.stop_gradient(h_x))
    posed = _Posed(Q_E, R_E, linalg.cholesky(jax.lax.stop_gradient(Q_E)), q_E, G_E, h_E, lo, hi)

    # the interior point's multipliers in the problem as posed: the held rows'
    # by least squares on the stationarity the held rows absorbed
    z_ipm = sol.z  # in the rows' given (unit max-norm) units
    if held is not None:
        v = jax.lax.stop_gradient(mv(Q_E, x_ipm - x_E) + q_E + mtv(G_E, to_posed(sol.z)))
        Kc, pinv_Kc = jax.lax.stop_gradient(K), jax.lax.stop_gradient(pinv_K)
        z_held = -mtv(pinv_Kc, v)
        N = jnp.eye(Kc.shape[0], dtype=dtype) - mm(Kc, pinv_Kc)  # null directions of dependent held rows
        z_held = active_set.nonnegative_shift(z_held, mv(N, chosen), chosen > 0, Kc)
        z_ipm = z_ipm.at[idx].add(z_held * k_scale * chosen)
    z_ipm = to_posed(z_ipm)
    tiny = 1e2 * jnp.finfo(dtype).eps
    working = (sol.z > sol.s) & (sol.z > tiny)
    if held is not None:  # the held rows, but for those the level wants to leave
        working = working.at[idx].set(working[idx] | ((chosen > 0) & (z_held >= 0)))

    # 2. active-set refinement of the problem as posed
    row_rank = active_set.row_rank_tolerance(dtype)
    found = jnp.bool_(False)
    x_ref, z_ref = x_ipm, z_ipm
    if G_x.shape[0] > 0:
        steps = REFINE_ITERATIONS if held is not None else REFINE_ITERATIONS_UNHELD
        ref = active_set.refine(Q_E, q_E, G_E, h_E, x_ipm - x_E, working, z_ipm, steps, row_rank)
        found = ref.found
        # its derivatives at the working set found
        W = jax.lax.stop_gradient(jnp.where(found, ref.working, False))
        w_ref = active_set.refined_solution(Q_E, q_E, G_E, h_E, W, z_ipm, row_rank, ref.w)
        x_ref, z_ref = x_E + w_ref, ref.z

    # 3. certificates; the first candidate that passes is the answer
    # both candidates in one traced certificate (batched over the two)
    certify = lambda x, z: _certify(opts, posed, lv, sigma, x_E, x, z)
    (res_ref, res_ipm), (gap_ref, gap_ipm) = jax.vmap(certify)(jnp.stack([x_ref, x_ipm]), jnp.stack([z_ref, z_ipm]))
    passes = lambda r, gp: (r <= opts.status_tolerance) & (gp <= opts.cost_tolerance)
    # (where no working set was found, the refined point is the cost's minimiser
    # without rows: a candidate like any other)
    use_ref = passes(res_ref, gap_ref) | (found & ~passes(res_ipm, gap_ipm))
    x = jnp.where(use_ref, x_ref, x_ipm)
    z = jnp.where(use_ref, z_ref, z_ipm)
    residual = jnp.where(use_ref, res_ref, res_ipm)
    gap = jnp.where(use_ref, gap_ref, gap_ipm)
    if G_x.shape[0] > 0:
        # a level with no cost keeps the point handed down where that is feasible
        idle &= row_violation(G_x, h_x, x_E) <= opts.status_tolerance
        x = jnp.where(idle, x_E, x)
        z = jnp.where(idle, 0.0, z)
        residual = jnp.where(idle, 0.0, residual)
        gap = jnp.where(idle, 0.0, gap)
    residual = jnp.maximum(residual, eq_res)
    slack = jax.lax.stop_gradient(h_x - mv(G_x, x))
    return LevelResult(x, residual, gap, valid, jax.lax.stop_gradient(z * s_E), slack, use_ref)


def solve_level_band(
    opts: SolverOptions,
    lv: Level,
    task_rows: Sequence[jax.Array],
    held: tuple[jax.Array, jax.Array, jax.Array] | None,
    glob_ineq: Sequence[Inequality],
    glob_eq: Sequence[Equality],
    x_prev: jax.Array,
    n: int,
    dtype: DTypeLike,
) -> LevelResult:
    """``method="band"``: the task rows above as ``|A_j x − A_j x_prev| ≤ band``,
    equalities to the solver as they are; certified on that QP."""
    H, g, valid = cost_matrices(lv, n, dtype)
    Q = regularize(H, opts)
    ineq = list(glob_ineq) + list(lv.inequalities)
    A_up = stack(list(task_rows), n, dtype)
    target = mv(A_up, x_prev)
    band = jnp.full(target.shape, opts.band_width, dtype)
    G = stack([t.G for t in ineq] + [A_up, -A_up], n, dtype)
    h = cat([t.h for t in ineq] + [target + band, band - target], dtype)
    eq = list(glob_eq) + list(lv.equalities)
    C = stack([e.C for e in eq], n, dtype)
    d = cat([e.d for e in eq], dtype)
    Q, g, sigma = normalize_cost(Q, g)
    sol = _solve_qp(opts, Q, g, G, h, C, d)
    residual = kkt_residual(Q, g, G, h, C, d, sol)
    if C.shape[0] == 0:
        Q_solved = linalg.add_diagonal(Q, opts.proximal)
        gap = relative_gap(lv, duality_gap(Q_solved, g, G, h, sol, opts.proximal), sigma, sol.x)
    else:
        gap = jnp.zeros((), dtype)
    p = len(ineq) and sum(t.h.shape[0] for t in ineq)
    return LevelResult(
        sol.x, residual, gap, valid, sol.z[:p], jax.lax.stop_gradient(h[:p] - mv(G[:p], sol.x)), jnp.bool_(False)
    )
