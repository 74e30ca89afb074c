"""The null-space projector and pseudo-inverse of :mod:`qpjax.solver.nullspace`
against NumPy's float64 SVD, and their derivatives against central finite
differences."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from qpjax.solver import nullspace


def _reference(F, rtol):
    """``(F⁺, I − F⁺F)`` from the float64 SVD with ``σ ≤ rtol σ_max`` as zero."""
    U, sv, Vt = np.linalg.svd(np.asarray(F, np.float64))
    keep = sv > rtol * sv[0]
    pinv = (Vt[: len(sv)][keep].T / sv[keep]) @ U[:, : len(sv)][:, keep].T
    return pinv, np.eye(F.shape[1]) - pinv @ np.asarray(F, np.float64)


def _rank_deficient(rng, r, n, rank):
    return rng.normal(size=(r, rank)) @ rng.normal(size=(rank, n))


decompose = jax.jit(nullspace.decompose, static_argnums=1)


@pytest.mark.parametrize("dtype, rtol, tol", [(np.float64, 1e-7, 1e-9), (np.float32, 1e-3, 2e-4)])
@pytest.mark.parametrize("shape", [(3, 7, 3), (6, 7, 4), (9, 5, 5), (4, 6, 1)])
def test_matches_the_svd(dtype, rtol, tol, shape):
    rng = np.random.default_rng(sum(shape))
    r, n, rank = shape
    for _ in range(5):
        F = _rank_deficient(rng, r, n, rank)
        pinv, P = map(np.asarray, decompose(jnp.asarray(F, dtype), rtol))
        pinv_ref, P_ref = _reference(F, rtol)
        assert np.abs(P - P_ref).max() < tol
        assert np.abs(pinv - pinv_ref).max() < tol * max(1.0, np.abs(pinv_ref).max())
        assert np.abs(F @ P).max() < 10 * tol * np.abs(F).max()  # P projects onto null(F)


def test_derivatives_match_finite_differences():
    """Along ``F(t) = (A + t dA)(B + t dB)``, rank 3 at every ``t``: the JVP at
    ``t = 0`` against central differences in float64."""
    with jax.enable_x64(True):
        rng = np.random.default_rng(0)
        A, dA = rng.normal(size=(2, 4, 3))
        B, dB = rng.normal(size=(2, 3, 6))
        F = lambda t: jnp.asarray((A + t * dA) @ (B + t * dB))
        (_, _), (dp, dP) = jax.jvp(lambda F: nullspace.decompose(F, 1e-9), (F(0.0),), (jnp.asarray(dA @ B + A @ dB),))
        eps = 1e-6
        p1, P1 = nullspace.decompose(F(eps), 1e-9)
        p0, P0 = nullspace.decompose(F(-eps), 1e-9)
        fd_P, fd_p = (P1 - P0) / (2 * eps), (p1 - p0) / (2 * eps)
        assert np.abs(fd_P).max() > 1e-2 and np.abs(fd_p).max() > 1e-2  # both move along this path
        assert np.allclose(dP, fd_P, atol=1e-6)
        assert np.allclose(dp, fd_p, atol=1e-6)


@pytest.mark.parametrize("r,n,rank", [(6, 7, 6), (13, 7, 7), (9, 7, 5), (13, 14, 10), (3, 7, 2)])
def test_gram_schmidt_projector_matches_numpy_pinv(r, n, rank):
    """Full-rank, redundant (more rows than columns) and rank-deficient stacks."""
    rng = np.random.default_rng(r * n + rank)
    F = rng.normal(size=(r, rank)) @ rng.normal(size=(rank, n))
    pinv, P = decompose(jnp.asarray(F), 1e-7)
    ref = np.linalg.pinv(F, rcond=1e-10)
    np.testing.assert_allclose(pinv, ref, atol=1e-10 * (1 + np.abs(ref).max()))
    np.testing.assert_allclose(P, np.eye(n) - ref @ F, atol=1e-10)
    # float32 with the float32 rank tolerance: same projector to ~1e-6
    pinv32, P32 = decompose(jnp.asarray(F, jnp.float32), 1e-3)
    np.testing.assert_allclose(P32, np.eye(n) - ref @ F, atol=5e-6)
