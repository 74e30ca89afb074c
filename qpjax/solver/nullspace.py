"""Pseudo-inverse and null-space projector of a stack of rows, with exact derivatives.

For ``F (r, n)``:

* ``pinv (n, r)``: the Moore-Penrose pseudo-inverse ``F⁺``;
* ``P (n, n)``: the orthogonal projector onto ``null(F)``, ``P = I − F⁺F``.

Both are basis-free (an orthonormal null-space basis is not unique and jumps
under perturbation when the null space has dimension ≥ 2), so their shape is
static and they are smooth wherever the rank is locally constant.

The rows of ``F`` are orthonormalised in order (classical Gram–Schmidt, twice,
unrolled over the static sizes), a row whose remainder is below ``rtol`` times
the largest row norm counted as dependent: ``Q`` the orthonormal rows,
``P = I − QᵀQ``. The columns of ``F`` likewise, ``F = Uᵀ R`` (``U (n, r)``
orthonormal rows, ``R`` upper triangular, a dependent column's diagonal set to
1): ``R⁻¹ U b`` is a least-squares solution of ``F x = b``, and
``F⁺ = (I − P) R⁻¹ U`` the one of least norm. Neither step forms ``FᵀF`` or
``TᵀT`` (no squared condition number), and both are elementwise arithmetic over
O(r + n) expressions, like :mod:`qpjax.solver.ipm`; a batched SVD is a library
call per problem (LAPACK / cuSOLVER) and was most of a 2-level solve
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

from qpjax.solver.linalg import back_substitute


def _orthonormal_rows(F: jax.Array, rtol: float) -> tuple[jax.Array, jax.Array]:
    """``(Q (r, n), T (r, r))`` with ``F = T Q`` on the kept rows: the rows of ``F``
    orthonormalised in order by classical Gram–Schmidt applied twice (CGS2, as
    orthogonal as the modified method applied twice, but each row is two
    matrix–vector products with the rows before it: O(r) expressions, not
    O(r²)). A row whose remainder is below ``rtol`` times the largest row norm
    is dependent: its row of ``Q`` and its diagonal entry of ``T`` are 0."""
    r, n = F.shape
    dtype = F.dtype
    threshold = jnp.maximum(rtol * jnp.max(jnp.sqrt(jnp.sum(F * F, axis=1))), 1e3 * jnp.finfo(dtype).tiny)
    rows = jax.lax.split(F, [1] * r, axis=0) if r else []
    Q = jnp.zeros((0, n), dtype)  # the orthonormal rows so far
    T_rows = []
    for i in range(r):
        v, c = rows[i].reshape(n), jnp.zeros((0,), dtype)
        for k in range(2 if i else 0):  # "twice is enough" (Kahan–Parlett) for orthogonality in float32
            ci = jnp.sum(Q * v[None, :], axis=1)
            v = v - jnp.sum(Q * ci[:, None], axis=0)
            c = ci if k == 0 else c + ci
        norm = jnp.sqrt(jnp.sum(v * v))
        keep = norm > threshold
        zero = jnp.zeros_like(norm)
        # lax.select, not jnp.where: this runs once per row of every stack (trace time)
        q = jax.lax.select(
            jnp.broadcast_to(keep, v.shape), v / jax.lax.select(keep, norm, zero + 1.0), jnp.zeros_like(v)
        )
        Q = jnp.concatenate([Q, q[None, :]])
        T_rows.append(jnp.concatenate([c, jax.lax.select(keep, norm, zero)[None], jnp.zeros((r - i - 1,), dtype)]))
    T = jnp.stack(T_rows) if r else jnp.zeros((0, 0), dtype)
    return Q, T


def _primal_gram_schmidt(F: jax.Array, rtol: float) -> tuple[jax.Array, jax.Array]:
    n = F.shape[1]
    Q, _ = _orthonormal_rows(F, rtol)
    P = jnp.eye(n, dtype=F.dtype) - Q.T @ Q
    U, Rt = _orthonormal_rows(F.T, rtol)  # Fᵀ = Rᵀ U: U's rows are F's orthonormal columns
    R = Rt.T
    R = R + jnp.diag((jnp.diagonal(R) == 0).astype(F.dtype))  # a dependent column's x_j is 0
    # R̃⁻¹ U: a basic least-squares solution per column of U
    X = jax.vmap(lambda u: back_substitute(R, u), in_axes=1, out_axes=1)(U)
    return X - P @ X, P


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
    A = pinv @ dF @ P
    dP = -A - A.T
    eye_r = jnp.eye(F.shape[0], dtype=F.dtype)
    dpinv = -pinv @ dF @ pinv + pinv @ pinv.T @ dF.T @ (eye_r - F @ pinv) + P @ dF.T @ pinv.T @ pinv
    return (pinv, P), (dpinv, dP)
