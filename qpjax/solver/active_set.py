"""Active-set refinement of one level QP: the interior point's answer made exact.

    minimize ½wᵀQw + qᵀw   s.t.   G w ≤ h          Q (n, n) ≻ 0,  G (p, n)

For a working set ``W`` of rows held as equalities, the optimum of the QP with
``G_W w = h_W`` and the multipliers of those rows are

    w_W = G_W⁺h_W − P_W (P_W Q P_W + c (I − P_W))⁻¹ P_W (Q G_W⁺h_W + q)
    z_W = −(G_W⁺)ᵀ (Q w_W + q)

with ``P_W`` the projector onto ``null(G_W)`` and ``G_W⁺`` the pseudo-inverse
(:mod:`qpjax.solver.nullspace`; every matrix of the size of ``Q``, no squared
condition number). ``w_W`` solves the QP exactly when ``G w_W ≤ h`` and
``z_W ≥ 0``. An interior point in float32 cannot take its slacks below its
floor (:data:`qpjax.solver.ipm.FLOOR_F32`), so its answer sits ``O(1e-5)``
inside the active bounds; this step puts it on them.

:func:`refine` is the primal active-set method (Nocedal & Wright, *Numerical
Optimization*, Alg. 16.3) from a feasible point, in a fixed number of steps:
from the working set's optimum, release the first row whose multiplier is
negative (Bland's rule, against cycling at degenerate vertices); otherwise
move towards it as far as the other rows allow and add the first row that
blocks. Every iterate is feasible; the first working set whose
optimum has nonnegative multipliers is the QP's solution. Rows held as
equalities that the QP wants to leave are released this way.
"""

from functools import partial
from typing import NamedTuple

import jax
import jax.numpy as jnp
from jax.typing import DTypeLike

from qpjax.solver import linalg, nullspace
from qpjax.solver.linalg import mm, mtv, mv


def row_rank_tolerance(dtype: DTypeLike) -> float:
    """Remainder (rows of unit norm) below which a working row counts as
    dependent on the rows before it: 1e-4 in float32, ``√eps`` in float64. Rows of
    the problem as posed that are nearly dependent (joint limits of two joints
    whose axes a singular configuration aligns, seen through the null space of
    the tasks above) need a decision finer than the task rows' rank tolerance
    (1e-3): measured on the 11 unsolved of 1024 states of the 3-level Panda,
    2 solved at 1e-3, 4 at 3.4e-4, 7 at 1e-4, 6 at 1e-5."""
    return 1e-4 if jnp.finfo(dtype).bits <= 32 else float(jnp.finfo(dtype).eps) ** 0.5


class Refined(NamedTuple):
    """``w (n,)``, ``z (p,)`` (0 off the working set), ``working (p,) bool``, and
    ``found``: the working set's solution is feasible with ``z ≥ 0``."""

    w: jax.Array
    z: jax.Array
    working: jax.Array
    found: jax.Array


def _forward(T, b, keep):
    """``y`` with ``Σ_{j≤i} T_ij y_j = b_i`` on the kept rows of lower-triangular ``T``, 0 on the others."""
    k = T.shape[0]
    if k == 0:
        return b
    Ts, bs, ks = linalg.entries(T), linalg.entries(b), linalg.entries(keep)
    y = []
    for i in range(k):
        s = linalg.minus_dot(bs[i], Ts[i][:i], y)
        y.append(jax.lax.select(ks[i], s / jax.lax.select(ks[i], Ts[i][i], jnp.ones_like(s)), jnp.zeros_like(s)))
    return linalg.assemble(y, (k,))


def _backward(T, b, keep, free):
    """``z`` with ``Σ_{j≥i} T_ji z_j = b_i`` on the kept rows (``Tᵀz = b``), ``free`` on the others."""
    k = T.shape[0]
    if k == 0:
        return b
    Ts, bs, ks, fs = linalg.entries(T), linalg.entries(b), linalg.entries(keep), linalg.entries(free)
    z = [None] * k
    for i in reversed(range(k)):
        s = linalg.minus_dot(bs[i], [Ts[j][i] for j in range(i + 1, k)], z[i + 1 :])
        z[i] = jax.lax.select(ks[i], s / jax.lax.select(ks[i], Ts[i][i], jnp.ones_like(s)), fs[i])
    return linalg.assemble(z, (k,))


def equality_qp(
    Q: jax.Array,
    q: jax.Array,
    G: jax.Array,
    h: jax.Array,
    working: jax.Array,
    score: jax.Array,
    rank_tolerance: float,
    differentiable: bool = True,
) -> tuple[jax.Array, jax.Array]:
    """``(w (n,), z (p,))``: the QP's optimum with the rows of ``working (p,) bool``
    held as equalities (module docstring). At most ``n`` rows can be
    independent: the ``min(p, n)`` working rows of largest ``score`` are held.
    Of the multipliers of rows that depend on each other, a nonnegative set is
    taken where one lies along their null direction (:func:`nonnegative_shift`).

    ``differentiable=False`` (the refinement's search) orthonormalises the held
    rows alone, ``G_W = T U`` (:func:`qpjax.solver.nullspace._orthonormal_rows`),
    and solves with the triangular ``T``: half the arithmetic of the
    pseudo-inverse, whose exact derivative the final solve needs."""
    p, n = G.shape
    k = min(p, n)
    # a zero row (one the equalities hold constant) is no row of the working set
    working = working & jax.lax.stop_gradient(jnp.any(G != 0, axis=1))
    rank = jax.lax.stop_gradient(jnp.where(working, 1.0 + jnp.abs(score), 0.0))
    top, idx = jax.lax.top_k(rank, k)
    held = (top > 0).astype(Q.dtype)
    G_w, h_w = G[idx] * held[:, None], h[idx] * held
    c = 1.0 + jnp.trace(Q) / n
    eye = jnp.eye(n, dtype=Q.dtype)
    if differentiable:
        pinv, P = nullspace.decompose(G_w, rank_tolerance)
        w0 = mv(pinv, h_w)
    else:
        U, T = nullspace._orthonormal_rows(G_w, rank_tolerance)
        keep = jnp.diagonal(T) != 0
        P = eye - mm(U.T, U)
        w0 = mtv(U, _forward(T, h_w, keep))
    L = linalg.cholesky(mm(mm(P, Q), P) + c * (eye - P))
    w = w0 - mv(P, linalg.cho_solve(L, mv(P, mv(Q, w0) + q)))
    r = mv(Q, w) + q
    if differentiable:
        z_w = -mtv(pinv, r)
        # dependent held rows: the multipliers are z_w + ν for ν in the left null space
        nu = jax.lax.stop_gradient(mv(jnp.eye(k, dtype=Q.dtype) - mm(G_w, pinv), held))
    else:
        z_w = _backward(T, -mv(U, r), keep, jnp.zeros((k,), Q.dtype))
        nu = _backward(T, jnp.zeros((k,), Q.dtype), keep, held)  # a dependent row's weight 1
    z_w = nonnegative_shift(z_w, nu, held > 0, G_w) * held
    return w, jnp.zeros((p,), Q.dtype).at[idx].add(z_w)


def nonnegative_shift(z: jax.Array, nu: jax.Array, mask: jax.Array, rows: jax.Array) -> jax.Array:
    """``z + t ν`` with ``t`` chosen to bring ``min_i (z_i + t ν_i)`` over ``mask`` up to
    0 where it can (the smallest such ``|t|``), else as close as it goes. ``ν``
    is a null direction of ``rows`` (the projection of the rows' 0/1 mask onto
    their left null space), so the shift leaves ``rowsᵀz`` unchanged: of the
    multipliers of dependent rows, it picks a nonnegative set along ``ν`` where
    there is one. Rows that the rank tolerance counts as dependent but are not
    quite (``‖rowsᵀν‖`` above rounding) keep ``t = 0`` where the shift would
    move ``rowsᵀz`` by more than ``√eps`` of ``z``'s size."""
    eps = jnp.finfo(z.dtype).eps
    scale = jnp.max(jnp.abs(nu) * mask, initial=0.0)
    # ν is the projection of 0/1 weights: entries of order 1 where rows depend on
    # each other, of rounding size where none do
    scale = jnp.where(scale > jnp.sqrt(eps), scale, 0.0)
    live = mask & (jnp.abs(nu) > 1e-3 * scale) & (scale > 0)
    cand = jnp.concatenate([jnp.zeros((1,), z.dtype), jnp.where(live, -z / jnp.where(live, nu, 1.0), 0.0)])
    low = lambda t: jnp.minimum(jnp.min(jnp.where(mask, z + t * nu, jnp.inf), initial=jnp.inf), 0.0)
    value = jax.vmap(low)(cand)
    best = jnp.max(value)
    t = cand[jnp.argmin(jnp.where(value >= best, jnp.abs(cand), jnp.inf))]
    t = jnp.where(jnp.isfinite(t) & (scale > 0), t, 0.0)
    moved = jnp.max(jnp.abs(mtv(rows, t * nu)), initial=0.0)
    t = jnp.where(moved <= jnp.sqrt(eps) * (1.0 + jnp.max(jnp.abs(z) * mask, initial=0.0)), t, 0.0)
    return z + jax.lax.stop_gradient(t) * nu


@partial(jax.custom_vjp, nondiff_argnums=(6,))
def refined_solution(
    Q: jax.Array,
    q: jax.Array,
    G: jax.Array,
    h: jax.Array,
    working: jax.Array,
    score: jax.Array,
    rank_tolerance: float,
    w: jax.Array,
) -> jax.Array:
    """``w``, the optimum :func:`refine` found for the working set ``working``,
    with the derivatives of :func:`equality_qp` there (the exact implicit
    derivatives of the QP for that active set), which the backward pass alone
    computes."""
    return w


def _refined_fwd(Q, q, G, h, working, score, rank_tolerance, w):
    return w, (Q, q, G, h, working, score)


def _refined_bwd(rank_tolerance, res, g):
    Q, q, G, h, working, score = res
    solve = lambda Q, q, G, h: equality_qp(Q, q, G, h, working, score, rank_tolerance)[0]
    grads = jax.vjp(solve, Q, q, G, h)[1](g)
    clean = lambda a: jnp.where(jnp.isfinite(a), a, 0.0)
    return (*(clean(a) for a in grads), None, None, jnp.zeros_like(g))


refined_solution.defvjp(_refined_fwd, _refined_bwd)


def refine(
    Q: jax.Array,
    q: jax.Array,
    G: jax.Array,
    h: jax.Array,
    w0: jax.Array,
    working: jax.Array,
    score: jax.Array,
    iterations: int,
    rank_tolerance: float,
) -> Refined:
    """Primal active-set steps (module docstring) from the feasible point ``w0``
    whose rows ``working (p,) bool`` are on their bounds; ``score (p,)`` ranks
    rows where more than ``n`` are in the working set. Where no working set is
    found, the last (feasible) iterate is returned with ``found`` False. Not
    differentiated: :func:`refined_solution` gives the result its derivatives."""
    Q, q, G, h, w0, score = (jax.lax.stop_gradient(a) for a in (Q, q, G, h, w0, score))
    p, n = G.shape
    eps = 100 * jnp.finfo(Q.dtype).eps
    tiny = jnp.finfo(Q.dtype).tiny
    # a row that depends on the working set's (parallel rows, a singular
    # configuration) is met there only to the rounding of the others'
    feasibility = jnp.sqrt(jnp.finfo(Q.dtype).eps)

    def step(_, carry):
        w, W, best = carry
        w_eq, z = equality_qp(Q, q, G, h, W, score, rank_tolerance, differentiable=False)
        d = w_eq - w
        size = 1.0 + jnp.max(jnp.abs(w), initial=0.0) + jnp.max(jnp.abs(w_eq), initial=0.0)
        # at the working set's optimum where that meets every row (else a row blocks
        # the step there and joins the working set)
        feasible = jnp.all(mv(G, w_eq) - h <= feasibility * (1.0 + jnp.abs(h) + mv(jnp.abs(G), jnp.abs(w_eq))))
        at_optimum = (jnp.max(jnp.abs(d), initial=0.0) <= jnp.sqrt(eps) * size) & feasible
        negative = W & (z < -eps * (1.0 + jnp.max(jnp.abs(z), initial=0.0)))
        slack = jnp.maximum(h - mv(G, w), 0.0)
        Gd = mv(G, d)
        ratio = jnp.where(
            ~W & (Gd > eps * mv(jnp.abs(G), jnp.abs(d)) + tiny), slack / jnp.where(Gd > 0, Gd, 1.0), jnp.inf
        )
        block = jnp.argmin(ratio)
        alpha = jnp.clip(jnp.min(ratio, initial=jnp.inf), 0.0, 1.0)
        moved = w + alpha * d
        W_moved = W | ((alpha < 1.0) & (jnp.arange(p) == block))
        found = at_optimum & ~jnp.any(negative) & jnp.all(jnp.isfinite(w_eq)) & jnp.all(jnp.isfinite(z))
        take = found & ~best.found
        best = Refined(*(jnp.where(take, a, b) for a, b in zip((w_eq, z, W, found), best)))
        # at the working set's optimum: release the rows the cost wants to leave; else step
        # one row at a time, the first negative one (Bland's rule: at a degenerate
        # vertex the most negative multiplier's row can be the next to block)
        release = jnp.arange(p) == jnp.argmax(negative)
        w = jnp.where(at_optimum, w, moved)
        W = jnp.where(at_optimum, W & ~(negative & release), W_moved)
        w = jnp.where(jnp.all(jnp.isfinite(w)), w, w0)
        return w, jnp.where(best.found, best.working, W), best

    none = Refined(w0, jnp.zeros((p,), Q.dtype), working, jnp.bool_(False))
    w, W, best = jax.lax.fori_loop(0, iterations, step, (w0, working, none))
    return Refined(jnp.where(best.found, best.w, w), best.z, best.working, best.found)
