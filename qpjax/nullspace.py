"""Pseudo-inverse and null-space projector of a stack of rows, with exact derivatives.

For ``F (r, n)``:

* ``pinv (n, r)``: the Moore-Penrose pseudo-inverse ``F⁺``;
* ``P (n, n)``: the orthogonal projector onto ``null(F)``, ``P = I − F⁺F``.

Both are basis-free (an orthonormal null-space basis is not unique and jumps
under perturbation when the null space has dimension ≥ 2), so their shape is
static and they are smooth wherever the rank is locally constant. They come
from one singular value decomposition ``F = U S Vᵀ`` (not the eigenvalues of
``FᵀF``, which square the condition number: in float32 that leaked ~1e-3 of a
lower level into a higher one), with ``σ_i ≤ rtol σ_max`` counted as zero. The
SVD's own derivatives are undefined for repeated singular values (a null space
of dimension ≥ 2 always has them), so :func:`decompose` carries its own JVP:

    dP   = −F⁺ dF P − (F⁺ dF P)ᵀ
    dF⁺  = −F⁺ dF F⁺ + F⁺F⁺ᵀ dFᵀ (I − F F⁺) + P dFᵀ F⁺ᵀ F⁺
"""

from functools import partial

import jax
import jax.numpy as jnp


def _primal(F, rtol):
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


@partial(jax.custom_jvp, nondiff_argnums=(1,))
def decompose(F: jax.Array, rtol: float):
    """``(F⁺ (n, r), P (n, n))`` of ``F (r, n)``; see the module docstring."""
    return _primal(F, rtol)


@decompose.defjvp
def _decompose_jvp(rtol, primals, tangents):
    (F,), (dF,) = primals, tangents
    pinv, P = _primal(F, rtol)
    A = pinv @ dF @ P
    dP = -A - A.T
    eye_r = jnp.eye(F.shape[0], dtype=F.dtype)
    dpinv = (-pinv @ dF @ pinv
             + pinv @ pinv.T @ dF.T @ (eye_r - F @ pinv)
             + P @ dF.T @ pinv.T @ pinv)
    return (pinv, P), (dpinv, dP)
