"""Pseudo-inverse and null-space projector of a stack of rows, with exact derivatives.

For ``F (r, n)``:

* ``pinv (n, r)``: the Moore-Penrose pseudo-inverse ``F⁺``;
* ``P (n, n)``: the orthogonal projector onto ``null(F)``, ``P = I − F⁺F``.

Both are basis-free (an orthonormal null-space basis is not unique and jumps
under perturbation when the null space has dimension ≥ 2), so their shape is
static and they are smooth wherever the rank is locally constant. They come
from one symmetric eigendecomposition ``FᵀF = V diag(λ) Vᵀ``, with
``λ_i ≤ (rtol σ_max)²`` counted as zero. ``eigh``'s own derivatives are
undefined for repeated eigenvalues, so :func:`decompose` carries its own JVP:

    dP   = −F⁺ dF P − (F⁺ dF P)ᵀ
    dF⁺  = −F⁺ dF F⁺ + F⁺F⁺ᵀ dFᵀ (I − F F⁺) + P dFᵀ F⁺ᵀ F⁺
"""

from functools import partial

import jax
import jax.numpy as jnp


def _primal(F, rtol):
    gram = F.T @ F
    lam, V = jnp.linalg.eigh(gram)
    lam_max = jnp.max(lam)
    tiny = jnp.finfo(F.dtype).tiny
    in_range = lam > jnp.maximum((rtol**2) * lam_max, 1e3 * tiny)
    N = V * (~in_range)[None, :]
    inv_lam = jnp.where(in_range, 1.0 / jnp.where(in_range, lam, 1.0), 0.0)
    pinv = (V * inv_lam[None, :]) @ (V.T @ F.T)
    return pinv, N @ N.T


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
