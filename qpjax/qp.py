"""One convex QP, solved by qpax: the only module that imports qpax.

    minimize ½ xᵀQx + qᵀx   s.t.   G x ≤ h,   C x = d

``Q (n, n)`` positive definite, ``G (p, n)``, ``C (m, n)``. Shapes are static;
``p`` or ``m`` may be 0.

Gradients. qpax's own ``solve_qp_primal`` returns ``x`` alone and smooths its
gradients with a fixed ``target_kappa = 1e-3`` (6-11 % off finite differences).
:func:`solve_qp` wraps qpax's PDIP in a ``custom_vjp`` of its own: the forward
pass returns the duals too (the hierarchy judges convergence from its own
residuals), and the backward pass differentiates the KKT conditions at the
solution relaxed to complementarity ``s_i z_i = κ`` (``qpax.relax_qp``), with
``κ`` a solver option. At ``κ → 0`` these are the exact implicit gradients of
the QP; at an active bound they are discontinuous, and ``κ > 0`` replaces the
kink by a smooth transition of width about ``√κ`` in the constraint slack.
"""

from functools import partial
from typing import NamedTuple

import jax
import jax.numpy as jnp
import qpax
from qpax.explicit.diff_qp import diff_qp


class QPSolution(NamedTuple):
    """Primal ``x (n,)``, slacks ``s (p,)``, inequality duals ``z (p,)``,
    equality duals ``y (m,)``."""

    x: jax.Array
    s: jax.Array
    z: jax.Array
    y: jax.Array


def _pdip(Q, q, C, d, G, h, iterations, tolerance):
    # solver_tol = 0 never stops early: exactly `iterations` steps per problem.
    x, s, z, y, _, _ = qpax.solve_qp(
        Q, q, C, d, G, h, backend="e",
        solver_tol=0.0 if tolerance is None else tolerance, max_iter=iterations,
    )
    return QPSolution(x, s, z, y)


def _kkt_solve(Q, q, C, d):
    """Equality-constrained (or unconstrained) QP by one linear solve."""
    n, m = Q.shape[0], C.shape[0]
    if m == 0:
        return QPSolution(jax.scipy.linalg.cho_solve(jax.scipy.linalg.cho_factor(Q), -q),
                          jnp.zeros(0, q.dtype), jnp.zeros(0, q.dtype), jnp.zeros(0, q.dtype))
    K = jnp.block([[Q, C.T], [C, jnp.zeros((m, m), Q.dtype)]])
    sol = jnp.linalg.solve(K, jnp.concatenate([-q, d]))
    return QPSolution(sol[:n], jnp.zeros(0, q.dtype), jnp.zeros(0, q.dtype), sol[n:])


@partial(jax.custom_vjp, nondiff_argnums=(6, 7, 8))
def _solve_ineq(Q, q, C, d, G, h, iterations, tolerance, kappa):
    return _pdip(Q, q, C, d, G, h, iterations, tolerance)


def _solve_ineq_fwd(Q, q, C, d, G, h, iterations, tolerance, kappa):
    sol = _pdip(Q, q, C, d, G, h, iterations, tolerance)
    xr, sr, zr, yr, _, _ = qpax.relax_qp(
        Q, q, C, d, G, h, sol.x, sol.s, sol.z, sol.y, backend="e",
        solver_tol=0.0, target_kappa=kappa, max_iter=min(iterations, 10),
    )
    return sol, (Q, q, C, d, G, h, xr, sr, zr, yr)


def _solve_ineq_bwd(iterations, tolerance, kappa, res, cotangent):
    Q, q, C, d, G, h, xr, sr, zr, yr = res
    # Only x is differentiated; cotangents of the duals are dropped.
    dQ, dq, dC, dd, dG, dh = diff_qp(Q, q, C, d, G, h, xr, sr, zr, yr, cotangent.x)
    return dQ, dq, dC, dd, dG, dh


_solve_ineq.defvjp(_solve_ineq_fwd, _solve_ineq_bwd)


def solve_qp(Q, q, G, h, C, d, *, iterations: int, tolerance: float | None, kappa: float) -> QPSolution:
    """Solve one QP (vmap it for a batch). See the module docstring.

    Args:
        Q: ``(n, n)``, q: ``(n,)``, G: ``(p, n)``, h: ``(p,)``, C: ``(m, n)``, d: ``(m,)``.
        iterations: interior-point iterations (exact count when ``tolerance`` is None).
        tolerance: qpax's KKT stopping tolerance, or None for a fixed count.
        kappa: complementarity relaxation used for gradients.
    """
    if G.shape[0] == 0:
        return _kkt_solve(Q, q, C, d)
    return _solve_ineq(Q, q, C, d, G, h, iterations, tolerance, kappa)


def kkt_residual(Q, q, G, h, C, d, sol: QPSolution) -> jax.Array:
    """Largest relative KKT residual of ``sol``: stationarity, primal feasibility
    and complementarity, each scaled by the size of the data it involves."""
    x, s, z, y = sol
    inf = lambda v: jnp.max(jnp.abs(v), initial=0.0)
    Qx = Q @ x
    stat = Qx + q + G.T @ z + C.T @ y
    r_stat = inf(stat) / (1.0 + jnp.maximum(jnp.maximum(inf(Qx), inf(q)), inf(G.T @ z)))
    Gx = G @ x
    r_ineq = jnp.max(jnp.maximum(Gx - h, 0.0), initial=0.0) / (1.0 + inf(h))
    r_eq = inf(C @ x - d) / (1.0 + inf(d))
    # complementarity with the true slack of the returned x
    slack = jnp.maximum(h - Gx, 0.0)
    r_comp = inf(jnp.maximum(z, 0.0) * slack) / (1.0 + inf(h) + inf(Qx) + inf(q))
    return jnp.max(jnp.stack([r_stat, r_ineq, r_eq, r_comp]))
