"""Pseudo-inverse and null-space projector of a stack of rows, with exact derivatives.

For ``F (r, n)``:

* ``pinv (n, r)``: the Moore-Penrose pseudo-inverse ``F⁺``;
* ``P (n, n)``: the orthogonal projector onto ``null(F)``, ``P = I − F⁺F``.

Both are basis-free (an orthonormal null-space basis is not unique and jumps
under perturbation when the null space has dimension ≥ 2), so their shape is
static and they are smooth wherever the rank is locally constant. Two ways to
compute them, with the same results wherever the rank is clear:

* ``"gram_schmidt"`` (default): the rows of ``F`` orthonormalised one by one
  (modified Gram–Schmidt, twice, unrolled over the static sizes), a row whose
  remainder is below ``rtol`` times the largest row norm counted as dependent;
  ``F = T Q`` with ``Q`` the orthonormal rows, ``P = I − QᵀQ``,
  ``F⁺ = Qᵀ (TᵀT)⁻¹ Tᵀ``. Elementwise arithmetic only, like :mod:`qpjax.solver.ipm`:
  a batched SVD (LAPACK / cuSOLVER per problem) was most of a 2-level solve.
* ``"svd"``: one singular value decomposition ``F = U S Vᵀ`` with
  ``σ_i ≤ rtol σ_max`` counted as zero (the reference in the tests).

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

from qpjax.solver.linalg import cho_solve, cholesky


def _primal_svd(F, rtol):
    r, n = F.shape
    k = min(r, n)
    U, sv, Vt = jnp.linalg.svd(F, full_matrices=True)  # U (r, r), sv (k,), Vt (n, n)
    tiny = jnp.finfo(F.dtype).tiny
    in_range = sv > jnp.maximum(rtol * sv[0], 1e3 * tiny)
    Vr = Vt[:k] * in_range[:, None]  # (k, n): rows spanning range(Fᵀ)
    P = jnp.eye(n, dtype=F.dtype) - Vr.T @ Vr
    inv_sv = jnp.where(in_range, 1.0 / jnp.where(in_range, sv, 1.0), 0.0)
    pinv = (Vt[:k].T * inv_sv[None, :]) @ U[:, :k].T
    return pinv, P


def _primal_gram_schmidt(F, rtol):
    r, n = F.shape
    dtype = F.dtype
    tiny = jnp.finfo(dtype).tiny
    norms = jnp.sqrt(jnp.sum(F * F, axis=1))
    threshold = jnp.maximum(rtol * jnp.max(norms), 1e3 * tiny)
    Q = []  # orthonormal rows (n,), zero where a row of F was dependent
    kept = []
    for i in range(r):
        v = F[i]
        for _ in range(2):  # "twice is enough" (Kahan-Parlett) for orthogonality in float32
            for q in Q:
                v = v - jnp.sum(q * v) * q
        norm = jnp.sqrt(jnp.sum(v * v))
        keep = norm > threshold
        Q.append(jnp.where(keep, v / jnp.where(keep, norm, 1.0), 0.0))
        kept.append(keep)
    Q = jnp.stack(Q)  # (r, n)
    T = F @ Q.T  # (r, r): F = T Q on the kept rows of Q (T's other columns are 0)
    P = jnp.eye(n, dtype=dtype) - Q.T @ Q
    dropped = 1.0 - jnp.stack(kept).astype(dtype)
    L = cholesky(T.T @ T + jnp.diag(dropped))
    Tpinv = jax.vmap(lambda col: cho_solve(L, col), in_axes=1, out_axes=1)(T.T)  # (TᵀT)⁻¹Tᵀ, (r, r)
    return Q.T @ Tpinv, P


METHODS = {"gram_schmidt": _primal_gram_schmidt, "svd": _primal_svd}


@partial(jax.custom_jvp, nondiff_argnums=(1, 2))
def decompose(F: jax.Array, rtol: float, method: str = "gram_schmidt"):
    """``(F⁺ (n, r), P (n, n))`` of ``F (r, n)``; see the module docstring."""
    return METHODS[method](F, rtol)


@decompose.defjvp
def _decompose_jvp(rtol, method, primals, tangents):
    (F,), (dF,) = primals, tangents
    pinv, P = METHODS[method](F, rtol)
    A = pinv @ dF @ P
    dP = -A - A.T
    eye_r = jnp.eye(F.shape[0], dtype=F.dtype)
    dpinv = -pinv @ dF @ pinv + pinv @ pinv.T @ dF.T @ (eye_r - F @ pinv) + P @ dF.T @ pinv.T @ pinv
    return (pinv, P), (dpinv, dP)
