"""One convex QP: the only module that calls a QP solver.

    minimize ½ xᵀQx + qᵀx   s.t.   G x ≤ h,   C x = d

``Q (n, n)`` positive definite, ``G (p, n)``, ``C (m, n)``. Shapes are static;
``p`` or ``m`` may be 0.

Solvers. With inequalities and no equalities (every level of the default
``"nullspace"`` method), ``backend="ipm"`` (default) runs qpjax's own
fixed-iteration interior point (:mod:`qpjax.solver.ipm`, unrolled for small dense
problems); ``backend="qpax"`` runs qpax's explicit PDIP, the reference it is
tested against. With equalities and inequalities (the ``"band"`` method with
equality constraints) qpax runs in either case. Without inequalities one KKT
solve suffices.

Gradients. qpax's own ``solve_qp_primal`` returns ``x`` alone and smooths its
gradients with a fixed ``target_kappa = 1e-3`` (6-11 % off finite differences).
Both backends here sit in a ``custom_vjp`` of qpjax's own: the forward pass
returns the duals too (the hierarchy judges convergence from its own
residuals), and the backward pass differentiates the KKT conditions at the
solution relaxed to complementarity ``s_i z_i = κ`` (``qpax.relax_qp``, or
:func:`qpjax.solver.ipm.centre`), with ``κ`` a solver option. At ``κ → 0`` these are the exact implicit gradients of
the QP; at an active bound they are discontinuous, and ``κ > 0`` replaces the
kink by a smooth transition of width about ``√κ`` in the constraint slack.
"""

from functools import partial
from typing import NamedTuple

import jax
import jax.numpy as jnp
import qpax
from qpax.explicit.pdip import factorize_kkt, solve_kkt_rhs

from qpjax.solver import ipm, linalg, nullspace
from qpjax.solver.linalg import mm, mtv, mv, vv


class QPSolution(NamedTuple):
    """Primal ``x (n,)``, slacks ``s (p,)``, inequality duals ``z (p,)``,
    equality duals ``y (m,)``."""

    x: jax.Array
    s: jax.Array
    z: jax.Array
    y: jax.Array


def _pdip(Q, q, G, h, C, d, iterations, tolerance):
    # solver_tol = 0 never stops early: exactly `iterations` steps per problem.
    x, s, z, y, _, _ = qpax.solve_qp(
        Q,
        q,
        C,
        d,
        G,
        h,
        backend="e",
        solver_tol=0.0 if tolerance is None else tolerance,
        max_iter=iterations,
    )
    return QPSolution(x, s, z, y)


def _kkt_solve(Q, q, C, d, proximal):  # no inequalities: (Q, q, C, d) of (Q, q, G, h, C, d)
    """Equality-constrained (or unconstrained) QP by one linear solve.

    Unconstrained, ``Q + ρI`` is factored once and two steps of iterative
    refinement against ``Q`` remove the proximal bias to ``O((ρ/λ)³)``."""
    n, m = Q.shape[0], C.shape[0]
    empty = jnp.zeros(0, q.dtype)
    if m == 0:
        L = linalg.cholesky(linalg.add_diagonal(Q, proximal))
        x = linalg.cho_solve(L, -q)
        for _ in range(2):
            x = x - linalg.cho_solve(L, mv(Q, x) + q)
        return QPSolution(x, empty, empty, empty)
    Q = linalg.add_diagonal(Q, proximal)
    K = jnp.block([[Q, C.T], [C, jnp.zeros((m, m), Q.dtype)]])
    sol = jnp.linalg.solve(K, jnp.concatenate([-q, d]))
    return QPSolution(sol[:n], empty, empty, sol[n:])


@partial(jax.custom_vjp, nondiff_argnums=(6, 7, 8))
def _solve_ineq(Q, q, G, h, C, d, iterations, tolerance, kappa):
    return _pdip(Q, q, G, h, C, d, iterations, tolerance)


def _solve_ineq_fwd(Q, q, G, h, C, d, iterations, tolerance, kappa):
    sol = _pdip(Q, q, G, h, C, d, iterations, tolerance)
    # Stop relaxing once the relaxed KKT residual is at the dtype's noise level:
    # Newton steps past that point drift to NaN in float32.
    relax_tol = 1e-11 if jnp.finfo(Q.dtype).bits > 32 else 1e-5
    xr, sr, zr, yr, _, _ = qpax.relax_qp(
        Q,
        q,
        C,
        d,
        G,
        h,
        sol.x,
        sol.s,
        sol.z,
        sol.y,
        backend="e",
        solver_tol=relax_tol,
        target_kappa=kappa,
        max_iter=min(iterations, 10),
    )
    finite = jnp.all(jnp.isfinite(jnp.concatenate([xr, sr, zr, yr])))
    floor = jnp.sqrt(kappa)
    xr = jnp.where(finite, xr, sol.x)
    sr = jnp.where(finite, sr, jnp.maximum(sol.s, floor))
    zr = jnp.where(finite, zr, jnp.maximum(sol.z, floor))
    yr = jnp.where(finite, yr, sol.y)
    return sol, (Q, q, C, d, G, h, xr, sr, zr, yr)


def _solve_ineq_bwd(iterations, tolerance, kappa, res, cotangent):
    """Implicit differentiation of the KKT conditions at the relaxed point.

    One solve of the (symmetrized) KKT system with the cotangent of ``x`` gives
    ``dx``, ``dλ̃ = λ dλ`` and ``dν``; then ``∂l/∂Q = ½(dx xᵀ + x dxᵀ)``,
    ``∂l/∂q = dx``, ``∂l/∂G = dλ̃ xᵀ + λ dxᵀ``, ``∂l/∂h = −dλ̃``,
    ``∂l/∂C = dν xᵀ + ν dxᵀ``, ``∂l/∂d = −dν``. (qpax 0.1.4's own ``diff_qp``
    scales the ``λ dxᵀ`` term of ``∂l/∂G`` by ``λ`` once more, which is wrong
    wherever a multiplier is not 0 or 1; measured against finite differences.)
    Only ``x`` is differentiated; cotangents of the duals are dropped.
    """
    Q, q, C, d, G, h, xr, sr, zr, yr = res
    g = cotangent.x
    P_inv_vec, L_H, L_F = factorize_kkt(Q, G, C, sr, zr)
    zeros_p = jnp.zeros(h.shape, g.dtype)
    dx, _, dlam_t, dnu = solve_kkt_rhs(
        G, C, sr, zr, P_inv_vec, L_H, L_F, -g, zeros_p, zeros_p, jnp.zeros(d.shape, g.dtype)
    )
    dQ = 0.5 * (jnp.outer(dx, xr) + jnp.outer(xr, dx))
    dG = jnp.outer(dlam_t, xr) + jnp.outer(zr, dx)
    dC = jnp.outer(dnu, xr) + jnp.outer(yr, dx)
    # A failed solve must not poison every gradient of a batch: its gradients are zero.
    clean = lambda a: jnp.where(jnp.isfinite(a), a, 0.0)
    return tuple(clean(a) for a in (dQ, dx, dG, -dlam_t, dC, -dnu))


_solve_ineq.defvjp(_solve_ineq_fwd, _solve_ineq_bwd)


# the relaxation towards s∘z = κ for gradients: Newton steps from the solution
CENTRE_ITERATIONS = 6


def _active_set_adjoint(Q, G, s, z, g, rank_tolerance):
    """``(dx, dλ̃, z_a)`` of the exact implicit gradient at the solution.

    The rows with ``z_i > s_i`` (and ``z_i`` above the dtype's noise) are the
    active set ``A``; the adjoint of the KKT conditions with ``G_A`` as
    equalities is

        dx = −Z (Zᵀ Q Z)⁻¹ Zᵀ ḡ,    dλ̃_A = −(G_A⁺)ᵀ (ḡ + Q dx),    dλ̃_i = 0 (i ∉ A)

    with ``Z`` the null space of ``G_A`` (its projector ``P``, so
    ``dx = −P (P Q P + c (I − P))⁻¹ P ḡ``). At most ``n`` rows can be
    independent: the ``min(p, n)`` of largest ``z`` are kept, the rest of the
    active rows are linearly dependent on them in every non-degenerate case.
    Unlike the relaxed system ``Q + Gᵀ diag(z/s) G``, whose weights reach 1e30
    in float32 at active bounds, every matrix here is of the size of ``Q``."""
    p, n = G.shape
    k = min(p, n)
    tiny = 1e2 * jnp.finfo(Q.dtype).eps
    active = (z > s) & (z > tiny)
    top, idx = jax.lax.top_k(jnp.where(active, z, 0.0), k)
    chosen = (top > 0).astype(Q.dtype)
    G_a = G[idx] * chosen[:, None]
    pinv, P = nullspace.decompose(G_a, rank_tolerance)
    c = 1.0 + jnp.trace(Q) / n
    L = linalg.cholesky(mm(mm(P, Q), P) + c * (jnp.eye(n, dtype=Q.dtype) - P))
    dx = -mv(P, linalg.cho_solve(L, mv(P, g)))
    dlam_a = -mtv(pinv, g + mv(Q, dx)) * chosen
    dlam_t = jnp.zeros((p,), Q.dtype).at[idx].add(dlam_a)
    return dx, dlam_t, jnp.where(active, z, 0.0)


def _interior_point(Q, q, G, h, iterations, tolerance, kernel):
    """The interior point's iterate: the XLA loop of :mod:`qpjax.solver.ipm`, or
    with ``kernel`` the same steps as one Pallas kernel over the batch
    (:mod:`qpjax.solver.pallas_ipm`; fixed iteration count only)."""
    if kernel:
        from qpjax.solver import pallas_ipm  # jax.experimental.pallas only where selected

        return pallas_ipm.solve(Q, q, G, h, iterations)
    return ipm.solve(Q, q, G, h, iterations, tolerance)


@partial(jax.custom_vjp, nondiff_argnums=(4, 5, 6, 7, 8))
def _solve_ipm(Q, q, G, h, iterations, tolerance, kappa, rank_tolerance, kernel):
    Q = 0.5 * (Q + Q.T)  # as qpax does: the cost sees the symmetric part of Q only
    st = _interior_point(Q, q, G, h, iterations, tolerance, kernel)
    return QPSolution(st.x, st.s, st.z, jnp.zeros((0,), Q.dtype))


def _solve_ipm_fwd(Q, q, G, h, iterations, tolerance, kappa, rank_tolerance, kernel):
    Q = 0.5 * (Q + Q.T)
    st = _interior_point(Q, q, G, h, iterations, tolerance, kernel)
    sol = QPSolution(st.x, st.s, st.z, jnp.zeros((0,), Q.dtype))
    if kappa is None:
        return sol, (G, st.x, st.s, st.z, Q)
    rel = ipm.centre(Q, q, G, h, st, kappa, CENTRE_ITERATIONS)
    finite = jnp.all(jnp.isfinite(jnp.concatenate([rel.x, rel.s, rel.z])))
    floor = jnp.sqrt(kappa)
    xr = jnp.where(finite, rel.x, st.x)
    sr = jnp.where(finite, rel.s, jnp.maximum(st.s, floor))
    zr = jnp.where(finite, rel.z, jnp.maximum(st.z, floor))
    return sol, (G, xr, sr, zr, Q)


def _solve_ipm_bwd(iterations, tolerance, kappa, rank_tolerance, kernel, res, cotangent):
    """As :func:`_solve_ineq_bwd` without equalities. ``kappa=None``: the exact
    active-set adjoint (:func:`_active_set_adjoint`); else ``H dx = −ḡ`` with
    ``H = Q + Gᵀ diag(z/s) G`` at the point relaxed to ``s∘z = κ`` and
    ``dλ̃ = (z/s)∘(G dx)``."""
    G, xr, sr, zr, Q = res
    if kappa is None:
        dx, dlam_t, zr = _active_set_adjoint(Q, G, sr, zr, cotangent.x, rank_tolerance)
    else:
        w, L = ipm.kkt_factor(Q, G, sr, zr)
        dx = linalg.cho_solve(L, -cotangent.x)
        dlam_t = w * mv(G, dx)
    dQ = 0.5 * (jnp.outer(dx, xr) + jnp.outer(xr, dx))
    dG = jnp.outer(dlam_t, xr) + jnp.outer(zr, dx)
    clean = lambda a: jnp.where(jnp.isfinite(a), a, 0.0)
    return tuple(clean(a) for a in (dQ, dx, dG, -dlam_t))


_solve_ipm.defvjp(_solve_ipm_fwd, _solve_ipm_bwd)


def solve_qp(
    Q: jax.Array,
    q: jax.Array,
    G: jax.Array,
    h: jax.Array,
    C: jax.Array,
    d: jax.Array,
    *,
    iterations: int,
    tolerance: float | None,
    kappa: float | None,
    proximal: float = 0.0,
    backend: str = "ipm",
    rank_tolerance: float = 1e-7,
) -> QPSolution:
    """Solve one QP (vmap it for a batch). See the module docstring.

    Args:
        Q: ``(n, n)``, q: ``(n,)``, G: ``(p, n)``, h: ``(p,)``, C: ``(m, n)``, d: ``(m,)``.
        iterations: interior-point iterations (exact count when ``tolerance`` is None).
        tolerance: the solver's KKT stopping tolerance, or None for a fixed count.
        kappa: complementarity relaxation used for gradients; None: the exact
            active-set gradient (``backend="ipm"``; qpax then relaxes to 1e-8).
        proximal: ``ρ`` added to the diagonal of ``Q`` so that it factors.
        backend: ``"ipm"``, ``"pallas"`` (the same interior point as one Pallas
            kernel over the batch; with ``tolerance`` set, the XLA loop) or
            ``"qpax"`` (module docstring).
        rank_tolerance: of the active rows, for the active-set gradient.
    """
    if G.shape[0] == 0:
        return _kkt_solve(Q, q, C, d, proximal)
    Q = linalg.add_diagonal(Q, proximal)
    if backend in ("ipm", "pallas") and C.shape[0] == 0:
        kernel = backend == "pallas" and tolerance is None
        return _solve_ipm(Q, q, G, h, iterations, tolerance, kappa, rank_tolerance, kernel)
    return _solve_ineq(Q, q, G, h, C, d, iterations, tolerance, 1e-8 if kappa is None else kappa)


def kkt_residual(
    Q: jax.Array, q: jax.Array, G: jax.Array, h: jax.Array, C: jax.Array, d: jax.Array, sol: QPSolution
) -> jax.Array:
    """Largest relative KKT residual of ``sol``, row by row: every component of
    stationarity, every inequality and equality row and every complementarity
    product is measured against the size of the data it involves itself, so a
    large entry elsewhere (a huge bound, a large cost) can never hide a wrong
    one.

    * stationarity ``|Qx + q + Gᵀz + Cᵀy|_j / (1 + (|Q||x| + |q| + |Gᵀ||z| + |Cᵀ||y|)_j)``;
    * feasibility ``max(G_i x − h_i, 0) / (1 + |h_i| + (|G||x|)_i)``, equalities alike;
    * complementarity ``z_i max(h_i − G_i x, 0) / (1 + |xᵀQx| + |qᵀx|)``: each
      term of the duality gap against the objective's size.
    """
    x, s, z, y = sol
    inf = lambda v: jnp.max(v, initial=0.0)
    ax, az, ay = jnp.abs(x), jnp.abs(z), jnp.abs(y)
    stat = mv(Q, x) + q + mtv(G, z) + mtv(C, y)
    stat_scale = 1.0 + mv(jnp.abs(Q), ax) + jnp.abs(q) + mtv(jnp.abs(G), az) + mtv(jnp.abs(C), ay)
    r_stat = inf(jnp.abs(stat) / stat_scale)
    Gx = mv(G, x)
    r_ineq = inf(jnp.maximum(Gx - h, 0.0) / (1.0 + jnp.abs(h) + mv(jnp.abs(G), ax)))
    r_eq = inf(jnp.abs(mv(C, x) - d) / (1.0 + jnp.abs(d) + mv(jnp.abs(C), ax)))
    slack = jnp.maximum(h - Gx, 0.0)
    objective = 1.0 + jnp.abs(vv(x, mv(Q, x))) + jnp.abs(vv(q, x))
    r_comp = inf(jnp.maximum(z, 0.0) * slack) / objective
    return jnp.max(jnp.stack([r_stat, r_ineq, r_eq, r_comp]))


def row_violation(G: jax.Array, h: jax.Array, x: jax.Array) -> jax.Array:
    """Largest relative violation ``max(G_i x − h_i, 0) / (1 + |h_i| + (|G||x|)_i)``
    of the rows ``G x ≤ h`` (0 for no rows)."""
    return jnp.max(jnp.maximum(mv(G, x) - h, 0.0) / (1.0 + jnp.abs(h) + mv(jnp.abs(G), jnp.abs(x))), initial=0.0)


def duality_gap(
    Q: jax.Array,
    q: jax.Array,
    G: jax.Array,
    h: jax.Array,
    sol: QPSolution,
    proximal: float = 0.0,
    factor: jax.Array | None = None,
) -> jax.Array:
    """An upper bound on ``f(x) − f*`` for the QP without equalities,
    ``f(x) = ½xᵀQx + qᵀx``, ``Q ≻ 0``, at a feasible ``x``: the Lagrangian
    duality gap for a dual ``z ≥ 0``,

        f(x) − g(z) = zᵀ(h − Gx) + ½ rᵀQ⁻¹r,    r = Qx + q + Gᵀz

    (``g(z) = min_x f(x) + zᵀ(Gx − h) ≤ f*``; an identity for every ``x`` and
    every ``z ≥ 0``). It is taken at two duals, the solver's ``z`` and ``z`` on
    the rows with ``z_i ≥ s_i`` only (an interior point leaves ``z_i s_i ≈ μ`` on
    rows far from their bound, which in the first form add ``z_i (h_i − G_i x)``
    though they hardly move ``x``), and the smaller is returned. A small
    stationarity residual along a direction of little curvature can hide a
    large cost error, which ``½ rᵀQ⁻¹r`` does not.

    ``proximal``: where ``Q`` is ``Q₀ + ρI`` with ``ρ`` a proximal term added to
    the QP of interest ``Q₀``, ``ρ² xᵀQ⁻¹x`` is added for the pull of that term
    (the first-order change of the cost on removing it, ``ρxᵀδ`` with the
    step ``δ = Q⁻¹ρx``). Along a direction of curvature ``λ`` of ``Q₀`` the
    pull's true cost is ``½ρ²x²/λ``, which the term bounds where ``λ ≥ ρ``;
    flatter directions count ``≈ ρx²``.

    ``factor``: the Cholesky factor of ``Q`` where the caller has it (several
    points of one QP are judged with one factorisation)."""
    x = sol.x
    L = linalg.cholesky(Q) if factor is None else factor
    slack = h - mv(G, x)

    def gap(z):
        r = mv(Q, x) + q + mtv(G, z)
        return vv(z, slack) + 0.5 * vv(r, linalg.cho_solve(L, r))

    z = jnp.maximum(sol.z, 0.0)
    pull = proximal**2 * vv(x, linalg.cho_solve(L, x))
    return jnp.minimum(gap(z), gap(jnp.where(z >= sol.s, z, 0.0))) + pull
