"""Pseudo-inverse and null-space basis of a stack of rows, with exact derivatives.

For ``F (r, n)`` of numerical rank ``k``:

* ``pinv (n, r)``: the Moore-Penrose pseudo-inverse ``F⁺``;
* ``N (n, n)``: ``n − k`` orthonormal columns spanning ``null(F)``, and ``k``
  columns of zeros, so its shape is static whatever the rank.

They come from one symmetric eigendecomposition ``FᵀF = V diag(λ) Vᵀ``;
``λ_i ≤ (rtol σ_max)²`` counts as zero. The derivatives of ``eigh`` are
undefined for repeated eigenvalues, which a null space of dimension ≥ 2 always
has, so :func:`decompose` carries its own JVP, valid wherever the rank is
locally constant (with ``P = N Nᵀ = I − F⁺F``):

    dP   = −F⁺ dF P − (F⁺ dF P)ᵀ
    dN   = dP N          (the basis moves with the subspace; any rotation
                          inside it changes nothing downstream)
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
    return pinv, N


@partial(jax.custom_jvp, nondiff_argnums=(1,))
def decompose(F: jax.Array, rtol: float):
    """``(F⁺ (n, r), N (n, n))`` of ``F (r, n)``; see the module docstring."""
    return _primal(F, rtol)


@decompose.defjvp
def _decompose_jvp(rtol, primals, tangents):
    (F,), (dF,) = primals, tangents
    pinv, N = _primal(F, rtol)
    P = N @ N.T
    A = pinv @ dF @ P
    dP = -A - A.T
    dN = dP @ N
    eye_r = jnp.eye(F.shape[0], dtype=F.dtype)
    dpinv = (-pinv @ dF @ pinv
             + pinv @ pinv.T @ dF.T @ (eye_r - F @ pinv)
             + P @ dF.T @ pinv.T @ pinv)
    return (pinv, N), (dpinv, dN)
