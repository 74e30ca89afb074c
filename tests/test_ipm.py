"""qpjax's own unrolled linear algebra against float64 references: the interior
point (qpjax.solver.ipm) against NumPy's Cholesky, Clarabel's QP solution, qpax (the
backend it replaces) and central finite differences; the Gram–Schmidt null-space
projector (qpjax.solver.nullspace) against NumPy's pseudo-inverse."""

import clarabel
import jax
import jax.numpy as jnp
import numpy as np
import pytest
import qpax
import scipy.sparse as sp

import qpjax
from qpjax.solver import ipm, linalg
from qpjax.solver.qp import solve_qp

N, P, B = 5, 12, 6


def random_qps(seed=0, n=N, p=P, batch=B):
    """Convex QPs with a bounded feasible set (box rows plus random rows), some bounds active."""
    rng = np.random.default_rng(seed)
    A = rng.normal(size=(batch, n + 1, n))
    Q = np.einsum("bki,bkj->bij", A, A) + 0.1 * np.eye(n)
    q = 3.0 * rng.normal(size=(batch, n))
    eye = np.eye(n)
    G = np.concatenate(
        [np.broadcast_to(np.concatenate([eye, -eye]), (batch, 2 * n, n)), rng.normal(size=(batch, p - 2 * n, n))],
        axis=1,
    )
    h = rng.uniform(0.2, 1.0, size=(batch, p))
    return Q, q, G, h


def clarabel_x(Q, q, G, h, duals=False):
    st = clarabel.DefaultSettings()
    st.verbose = False
    st.tol_gap_abs = st.tol_gap_rel = st.tol_feas = 1e-12
    sol = clarabel.DefaultSolver(
        sp.csc_matrix(np.triu(Q)), q, sp.csc_matrix(G), h, [clarabel.NonnegativeConeT(len(h))], st
    ).solve()
    return (np.asarray(sol.x), np.asarray(sol.z)) if duals else np.asarray(sol.x)


@pytest.mark.parametrize("n", [N, 14])  # scalar-unrolled and column forms (ipm.SCALAR_UNROLL_MAX_N)
def test_cholesky_and_solve_match_numpy(n):
    Q, q, _, _ = random_qps(1, n=n, p=2 * n + 2)
    L = jax.vmap(linalg.cholesky)(jnp.asarray(Q))
    np.testing.assert_allclose(L, np.linalg.cholesky(Q), rtol=1e-12, atol=1e-12)
    x = jax.vmap(linalg.cho_solve)(L, jnp.asarray(q))
    np.testing.assert_allclose(x, np.linalg.solve(Q, q[..., None])[..., 0], rtol=1e-10, atol=1e-10)


@pytest.mark.parametrize("dtype,tol", [(jnp.float64, 1e-8), (jnp.float32, 2e-3)])
def test_solution_matches_clarabel_and_qpax(dtype, tol):
    Q, q, G, h = random_qps(2)
    ref = np.stack([clarabel_x(*(a[i] for a in (Q, q, G, h))) for i in range(B)])
    args = [jnp.asarray(a, dtype) for a in (Q, q, G, h)]
    x = np.asarray(jax.jit(jax.vmap(lambda *a: ipm.solve(*a, 25).x))(*args))
    scale = 1.0 + np.max(np.abs(ref))
    assert np.max(np.abs(x - ref)) / scale < tol
    x_qpax = np.asarray(
        jax.jit(
            jax.vmap(
                lambda Q, q, G, h: qpax.solve_qp(
                    Q, q, jnp.zeros((0, N), dtype), jnp.zeros((0,), dtype), G, h, solver_tol=0.0, max_iter=25
                )[0]
            )
        )(*args)
    )
    # the same algorithm: agreement with qpax is as good as either's with the reference
    assert np.max(np.abs(x - x_qpax)) / scale < tol


def test_tolerance_mode_stops_within_tolerance():
    Q, q, G, h = (jnp.asarray(a) for a in random_qps(3))
    st = jax.jit(jax.vmap(lambda *a: ipm.solve(*a, 60, tolerance=1e-9)))(Q, q, G, h)
    res = jax.vmap(ipm.residual)(Q, q, G, h, st)
    assert np.all(np.asarray(res) <= 1e-9)
    ref = np.stack([clarabel_x(*(np.asarray(a[i]) for a in (Q, q, G, h))) for i in range(B)])
    # the √eps floor on s and z (as in qpax) limits x to about 1e-6 (float64)
    np.testing.assert_allclose(st.x, ref, atol=2e-6)


def test_tolerance_mode_returns_a_finite_iterate_on_infeasible_problems():
    """float32, the stopping tolerance set: problems with contradicting rows
    (x₀ ≤ −1 and −x₀ ≤ −1, infeasible by a rank-free argument) drive the iterates
    to overflow; what is returned is finite there, as in the fixed-count mode, and
    the feasible problems of the batch still meet the tolerance."""
    Q, q, G, h = random_qps(6)
    h = h.copy()
    h[:3, 0], h[:3, N] = -1.0, -1.0  # rows e₀ and −e₀ of the box: x₀ ≤ −1 and x₀ ≥ 1
    args = [jnp.asarray(a, jnp.float32) for a in (Q, q, G, h)]
    for tol in (None, 1e-4):
        st = jax.jit(jax.vmap(lambda *a, tol=tol: ipm.solve(*a, 40, tolerance=tol)))(*args)
        assert all(np.all(np.isfinite(np.asarray(a))) for a in st), tol
    res = np.asarray(jax.vmap(ipm.residual)(*args, st))
    assert np.all(res[3:] <= 1e-4) and np.all(res[:3] > 1e-2)  # the infeasible ones are not met


def test_gradient_matches_finite_differences():
    """∂/∂(Q, q, G, h) of a scalar of x, through the custom VJP (relaxed KKT point,
    κ = 1e-10 here so that the relaxation's smoothing is below the FD error)."""
    Q, q, G, h = (a[0] for a in random_qps(4))
    rng = np.random.default_rng(5)
    c = rng.normal(size=N)

    def f(Q, q, G, h):
        x = solve_qp(
            Q, q, G, h, jnp.zeros((0, N)), jnp.zeros((0,)), iterations=30, tolerance=None, kappa=1e-10, backend="ipm"
        ).x
        return jnp.dot(c, x)

    args = [jnp.asarray(a) for a in (Q, q, G, h)]
    grads = jax.jit(jax.grad(f, argnums=(0, 1, 2, 3)))(*args)
    f = jax.jit(f)
    eps = 1e-6
    for k, (a, g) in enumerate(zip(args, grads)):
        flat = np.asarray(a).ravel()
        fd = np.zeros_like(flat)
        for i in range(flat.size):
            up, dn = flat.copy(), flat.copy()
            up[i] += eps
            dn[i] -= eps
            lift = lambda v: jnp.asarray(v.reshape(a.shape))  # noqa: E731
            fd[i] = (
                f(*[lift(up) if j == k else args[j] for j in range(4)])
                - f(*[lift(dn) if j == k else args[j] for j in range(4)])
            ) / (2 * eps)
        g = np.asarray(g).ravel()
        assert np.linalg.norm(g - fd) <= 1e-4 * (1.0 + np.linalg.norm(fd)), (k, g, fd)


@pytest.mark.slow
def test_backends_agree_on_a_hierarchy():
    """The same 2-level hierarchy with bounds, solved with each backend."""
    rng = np.random.default_rng(6)
    n = 6
    levels = [
        qpjax.LeastSquares(jnp.asarray(rng.normal(size=(3, n))), jnp.asarray(rng.normal(size=3))),
        qpjax.LeastSquares(jnp.eye(n), jnp.asarray(rng.normal(size=n))),
    ]
    ineq = [qpjax.Inequality(jnp.concatenate([jnp.eye(n), -jnp.eye(n)]), jnp.full(2 * n, 0.4))]
    sols = {
        b: jax.jit(
            lambda lv, iq, b=b: qpjax.solve_hierarchy(lv, iq, options=qpjax.SolverOptions(iterations=25, backend=b))
        )(levels, ineq)
        for b in ("ipm", "qpax")
    }
    assert all(int(s.status) == qpjax.Status.SOLUTION_FOUND for s in sols.values())
    np.testing.assert_allclose(sols["ipm"].x, sols["qpax"].x, atol=1e-8)


def test_unknown_backend_is_an_error():
    with pytest.raises(ValueError, match="backend"):
        qpjax.SolverOptions(backend="osqp")


@pytest.mark.parametrize("n", [3, 7, 14])  # 14: above linalg.SCALAR_UNROLL_MAX_N (column loops)
def test_small_linear_algebra_matches_numpy(n):
    """Cholesky factor, Cholesky solve and back substitution against numpy/scipy."""
    import scipy.linalg

    rng = np.random.default_rng(n)
    A = rng.normal(size=(n, n))
    H = A @ A.T + 0.1 * np.eye(n)
    b = rng.normal(size=n)
    R = np.triu(rng.normal(size=(n, n))) + 3 * np.eye(n)
    L, x, y = jax.jit(
        lambda H, b, R: (linalg.cholesky(H), linalg.cho_solve(linalg.cholesky(H), b), linalg.back_substitute(R, b))
    )(H, b, R)
    np.testing.assert_allclose(L, np.linalg.cholesky(H), rtol=1e-10, atol=1e-12)
    np.testing.assert_allclose(x, np.linalg.solve(H, b), rtol=1e-8, atol=1e-10)
    np.testing.assert_allclose(y, scipy.linalg.solve_triangular(R, b), rtol=1e-10, atol=1e-12)


def test_fused_products_match_numpy_under_vmap():
    """``linalg.mv``, ``mtv``, ``mm``, ``vv`` of per-problem matrices, batched as the
    controllers batch them, against numpy's products problem by problem."""
    rng = np.random.default_rng(0)
    A, B = rng.normal(size=(5, 4, 7)), rng.normal(size=(5, 7, 3))
    x, y, z = rng.normal(size=(5, 7)), rng.normal(size=(5, 4)), rng.normal(size=(5, 7))
    prods = jax.jit(
        jax.vmap(lambda A, B, x, y, z: (linalg.mv(A, x), linalg.mtv(A, y), linalg.mm(A, B), linalg.vv(x, z)))
    )(A, B, x, y, z)
    expected = (
        np.einsum("bij,bj->bi", A, x),
        np.einsum("bij,bi->bj", A, y),
        np.einsum("bij,bjk->bik", A, B),
        np.einsum("bi,bi->b", x, z),
    )
    for got, want in zip(prods, expected):
        np.testing.assert_allclose(got, want, rtol=1e-12, atol=1e-12)


def test_duality_gap_bounds_the_cost_error_against_clarabel():
    """``qp.duality_gap`` at a feasible point is at least its cost above
    Clarabel's optimum for any dual, equal to it at Clarabel's dual (where
    ``g(z*) = f*``), and at the interior point's solution at the dtype's noise."""
    from qpjax.solver.qp import QPSolution, duality_gap

    Q, q, G, h = random_qps(4)
    rng = np.random.default_rng(4)
    f = lambda i, x: 0.5 * x @ Q[i] @ x + q[i] @ x
    gap = jax.jit(lambda Q, q, G, h, x, s, z: duality_gap(Q, q, G, h, QPSolution(x, s, z, jnp.zeros(0))))
    for i in range(B):
        x_ref, z_ref = clarabel_x(Q[i], q[i], G[i], h[i], duals=True)
        f_ref = f(i, x_ref)
        for scale in (1e-3, 1e-1):  # feasible points near the optimum: shrunk towards 0 (strictly feasible)
            x = (1 - scale) * x_ref
            assert np.all(G[i] @ x <= h[i])
            error = f(i, x) - f_ref
            assert error > 0
            s = h[i] - G[i] @ x
            for z in (rng.uniform(0.0, 2.0, size=P), z_ref * rng.uniform(0.5, 1.5, size=P)):
                assert float(gap(Q[i], q[i], G[i], h[i], x, s, z)) >= error - 1e-10
            np.testing.assert_allclose(float(gap(Q[i], q[i], G[i], h[i], x, s, z_ref)), error, rtol=1e-6, atol=1e-10)
        st = ipm.solve(*(jnp.asarray(a[i]) for a in (Q, q, G, h)), 25)
        at_solution = float(gap(Q[i], q[i], G[i], h[i], st.x, st.s, st.z))
        assert -1e-12 <= at_solution < 1e-8 * (1 + abs(f_ref))
        assert at_solution >= f(i, np.asarray(st.x)) - f_ref - 1e-10


def test_proximal_pull_in_the_gap_bounds_the_cost_of_the_proximal_term():
    """At the exact solution of the proximal QP (``Q + ρI``, Clarabel), the gap with
    ``proximal=ρ`` is at least the cost above the optimum of the QP of ``Q``, and,
    with no bound active, within 2.5× of it where every curvature is well above
    ``ρ`` (``½ρ‖x‖²`` there is ``λ/ρ`` times too large)."""
    from qpjax.solver.qp import QPSolution, duality_gap

    Q, q, G, h = random_qps(5)
    rho = 1e-3
    gap = jax.jit(lambda Q, q, G, h, x, s, z: duality_gap(Q, q, G, h, QPSolution(x, s, z, jnp.zeros(0)), rho))
    f = lambda i, x: 0.5 * x @ Q[i] @ x + q[i] @ x
    for i in range(B):
        Q_rho = Q[i] + rho * np.eye(N)
        for h_i in (h[i], h[i] + 1e3):  # bounds active; none active
            x, z = clarabel_x(Q_rho, q[i], G[i], h_i, duals=True)
            error = f(i, x) - f(i, clarabel_x(Q[i], q[i], G[i], h_i))
            bound = float(gap(Q_rho, q[i], G[i], h_i, x, h_i - G[i] @ x, z))
            assert bound >= error - 1e-12, (i, bound, error)
        assert error > 1e-9 and bound <= 2.5 * error + 1e-10, (i, bound, error)
        assert 0.5 * rho * x @ x > 10 * error  # the form it replaces
