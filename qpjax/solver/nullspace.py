"""Pseudo-inverse and null-space projector of a stack of rows, with exact derivatives.

For ``F (r, n)``:

* ``pinv (n, r)``: the Moore-Penrose pseudo-inverse ``F⁺``;
* ``P (n, n)``: the orthogonal projector onto ``null(F)``, ``P = I − F⁺F``.

Both are basis-free (an orthonormal null-space basis is not unique and jumps
under perturbation when the null space has dimension ≥ 2), so their shape is
static and they are smooth wherever the rank is locally constant.

The rows of ``F`` are orthonormalised in order (classical Gram–Schmidt, twice,
one loop step a row), a row whose remainder is below ``rtol`` times
the largest row norm counted as dependent: ``Q`` the orthonormal rows,
``P = I − QᵀQ``. The columns of ``F`` likewise, ``F = Uᵀ R`` (``U (n, r)``
orthonormal rows, ``R`` upper triangular, a dependent column's diagonal set to
1): ``R⁻¹ U b`` is a least-squares solution of ``F x = b``, and
``F⁺ = (I − P) R⁻¹ U`` the one of least norm. Neither step forms ``FᵀF`` or
``TᵀT`` (no squared condition number), and both are elementwise arithmetic
and sums over the batch, like :mod:`qpjax.solver.ipm`, in a loop whose step
is traced and compiled once, whatever the number of rows; a batched SVD is a
library call per problem (LAPACK / cuSOLVER) and was most of a 2-level solve
(``benchmarks/compile_times.py``). ``tests/test_nullspace.py`` checks both
results and the derivatives against NumPy's float64 SVD and finite differences.

Not the eigenvalues of ``FᵀF``, which square the condition number: in float32
that leaked ~1e-3 of a lower level into a higher one. The SVD's own
derivatives are undefined for repeated singular values (a null space of
dimension ≥ 2 always has them), so :func:`decompose` carries its own JVP:

    dP   = −F⁺ dF P − (F⁺ dF P)ᵀ
    dF⁺  = −F⁺ dF F⁺ + F⁺F⁺ᵀ dFᵀ (I − F F⁺) + P dFᵀ F⁺ᵀ F⁺
"""

from functools import partial

import jax
import jax.numpy as jnp

from qpjax.solver.linalg import back_substitute, mm, mtv, mv


def _orthonormal_rows(F: jax.Array, rtol: float) -> tuple[jax.Array, jax.Array]:
    """``(Q (r, n), T (r, r))`` with ``F = T Q`` on the kept rows: the rows of ``F``
    orthonormalised in order by classical Gram–Schmidt applied twice (CGS2, as
    orthogonal as the modified method applied twice, but each row is two
    matrix–vector products with the rows before it). A row whose remainder is
    below ``rtol`` times the largest row norm is dependent: its row of ``Q``
    and its diagonal entry of ``T`` are 0.

    One loop step a row (``lax.fori_loop``: the step is compiled once, whatever
    ``r``); the rows of ``Q`` not yet computed are 0, so the products with
    ``Q`` are those with the rows before the current one."""
    r, n = F.shape
    dtype = F.dtype
    if r == 0:
        return jnp.zeros((0, n), dtype), jnp.zeros((0, 0), dtype)
    threshold = jnp.maximum(rtol * jnp.max(jnp.sqrt(jnp.sum(F * F, axis=1))), 1e3 * jnp.finfo(dtype).tiny)

    def row(i, QT):
        Q, T = QT
        v = jax.lax.dynamic_index_in_dim(F, i, keepdims=False)
        c = jnp.zeros((r,), dtype)
        for _ in range(2):  # "twice is enough" (Kahan–Parlett) for orthogonality in float32
            ci = mv(Q, v)
            v = v - mtv(Q, ci)
            c = c + ci
        norm = jnp.sqrt(jnp.sum(v * v))
        keep = norm > threshold
        q = jnp.where(keep, v / jnp.where(keep, norm, 1.0), 0.0)
        t = c + jnp.where(jnp.arange(r) == i, jnp.where(keep, norm, 0.0), 0.0)
        return jax.lax.dynamic_update_index_in_dim(Q, q, i, 0), jax.lax.dynamic_update_index_in_dim(T, t, i, 0)

    return jax.lax.fori_loop(0, r, row, (jnp.zeros((r, n), dtype), jnp.zeros((r, r), dtype)))


def _primal_gram_schmidt(F: jax.Array, rtol: float) -> tuple[jax.Array, jax.Array]:
    n = F.shape[1]
    Q, _ = _orthonormal_rows(F, rtol)
    P = jnp.eye(n, dtype=F.dtype) - mm(Q.T, Q)
    U, Rt = _orthonormal_rows(F.T, rtol)  # Fᵀ = Rᵀ U: U's rows are F's orthonormal columns
    R = Rt.T
    R = R + jnp.diag((jnp.diagonal(R) == 0).astype(F.dtype))  # a dependent column's x_j is 0
    # R̃⁻¹ U: a basic least-squares solution per column of U
    X = jax.vmap(lambda u: back_substitute(R, u), in_axes=1, out_axes=1)(U)
    return X - mm(P, X), P


@partial(jax.custom_jvp, nondiff_argnums=(1,))
def decompose(F: jax.Array, rtol: float) -> tuple[jax.Array, jax.Array]:
    """``(F⁺ (n, r), P (n, n))`` of ``F (r, n)``; a row (column) whose remainder
    after the ones before it is below ``rtol`` times the largest row (column)
    norm counts as dependent. See the module docstring."""
    return _primal_gram_schmidt(F, rtol)


@decompose.defjvp
def _decompose_jvp(rtol, primals, tangents):
    (F,), (dF,) = primals, tangents
    pinv, P = _primal_gram_schmidt(F, rtol)
    A = mm(mm(pinv, dF), P)
    dP = -A - A.T
    eye_r = jnp.eye(F.shape[0], dtype=F.dtype)
    dpinv = (
        -mm(mm(pinv, dF), pinv)
        + mm(mm(mm(pinv, pinv.T), dF.T), eye_r - mm(F, pinv))
        + mm(mm(mm(P, dF.T), pinv.T), pinv)
    )
    return (pinv, P), (dpinv, dP)
