"""The small dense linear algebra of the level solves and the controllers:
products of small matrices as fused multiply-and-sum, Cholesky factor and
solve unrolled over the static size (no LAPACK / cuSOLVER call: batched calls
of those on 7 × 7 matrices cost more in dispatch than in arithmetic), and the
full-precision context for matrix products on GPUs.

Products: under ``vmap`` a ``dot`` of per-problem matrices is a batched
``dot_general``, which XLA's CPU backend runs as one small matrix–vector call
per problem (and compiles as a kernel of its own); :func:`mv`, :func:`mtv`
and :func:`mm` are the same sums as elementwise products and one reduction,
which XLA fuses with their neighbours (``benchmarks/compile_times.py``,
``benchmarks/peers.py``)."""

import functools
from collections.abc import Callable
from typing import Any, TypeVar

import jax
import jax.numpy as jnp


def mv(A: jax.Array, x: jax.Array) -> jax.Array:
    """``A x`` for ``A (m, n)``, ``x (n,)``."""
    return jnp.sum(A * x[None, :], axis=1)


def mtv(A: jax.Array, y: jax.Array) -> jax.Array:
    """``Aᵀ y`` for ``A (m, n)``, ``y (m,)``."""
    return jnp.sum(A * y[:, None], axis=0)


def mm(A: jax.Array, B: jax.Array) -> jax.Array:
    """``A B`` for ``A (m, k)``, ``B (k, n)``."""
    return jnp.sum(A[:, :, None] * B[None, :, :], axis=1)


def vv(a: jax.Array, b: jax.Array) -> jax.Array:
    """``aᵀ b`` for two ``(n,)`` vectors."""
    return jnp.sum(a * b)


def _dot(a, b):
    """``Σ a_k b_k`` over two Python lists of scalars (0 for empty lists)."""
    out = 0.0
    for k, (u, v) in enumerate(zip(a, b)):
        out = u * v if k == 0 else out + u * v
    return out


def minus_dot(c: jax.Array, a: list, b: list) -> jax.Array:
    """``c − Σ a_k b_k`` (``c`` itself for empty lists: no operation)."""
    return c - _dot(a, b) if len(a) else c


def entries(A: jax.Array) -> list:
    """The entries of ``A`` (``(n,)`` or ``(n, m)``) as ``(1,)`` arrays, a list
    (of rows), by one ``split``: indexing each entry would trace a slice and a
    squeeze per entry, and each use again."""
    flat = jax.lax.split(A.reshape(-1), [1] * A.size)
    if A.ndim == 1:
        return list(flat)
    m = A.shape[1]
    return [list(flat[i * m : (i + 1) * m]) for i in range(A.shape[0])]


def assemble(entries: list, shape: tuple) -> jax.Array:
    """The array of ``shape`` from its entries in row-major order (``(1,)`` arrays): one concatenate."""
    return jnp.concatenate(entries).reshape(shape)


# Up to this size the factorisation and solves are unrolled into scalar
# arithmetic (O(n³) expressions); above it they loop over columns with vector
# operations (O(n) expressions), which compile in a fraction of the time and run
# faster at the torque controller's 14 variables (benchmarks/compile_times.py).
SCALAR_UNROLL_MAX_N = 10


def _cholesky_columns(H):
    n = H.shape[-1]
    tiny = jnp.finfo(H.dtype).tiny
    rows = jnp.arange(n)
    L = jnp.zeros_like(H)
    for j in range(n):
        v = H[:, j] - jnp.sum(L * L[j][None, :], axis=1)  # L's columns ≥ j are still 0
        pivot = jnp.sqrt(jnp.maximum(v[j], tiny))
        L = L.at[:, j].set(jnp.where(rows >= j, v / pivot, 0.0))
    return L


def _cho_solve_columns(L, b):
    n = L.shape[-1]
    y = jnp.zeros_like(b)
    for i in range(n):
        y = y.at[i].set((b[i] - jnp.sum(L[i] * y)) / L[i, i])
    x = jnp.zeros_like(b)
    for i in reversed(range(n)):
        x = x.at[i].set((y[i] - jnp.sum(L[:, i] * x)) / L[i, i])
    return x


def cholesky(H: jax.Array) -> jax.Array:
    """Lower factor ``L (n, n)`` of ``H = L Lᵀ``, unrolled into scalar arithmetic
    (``n ≤ SCALAR_UNROLL_MAX_N``; column by column above).

    Every entry is its own scalar expression, so under ``vmap`` each becomes one
    contiguous vector over the batch and XLA fuses the whole factorisation into
    elementwise loops (one thread per problem on a GPU). A pivot below the
    dtype's ``tiny`` is replaced by ``tiny`` (no NaN; a singular ``H`` then gives
    a large, finite solution that the caller's residual check rejects)."""
    n = H.shape[-1]
    if n > SCALAR_UNROLL_MAX_N:
        return _cholesky_columns(H)
    tiny = jnp.finfo(H.dtype).tiny
    Hs = entries(H)
    L = [[None] * n for _ in range(n)]
    for j in range(n):
        pivot = jnp.sqrt(jnp.maximum(minus_dot(Hs[j][j], L[j][:j], L[j][:j]), tiny))
        L[j][j] = pivot
        inv = 1.0 / pivot
        for i in range(j + 1, n):
            L[i][j] = minus_dot(Hs[i][j], L[i][:j], L[j][:j]) * inv
    zero = jnp.zeros((1,), H.dtype)
    return assemble([L[i][j] if j <= i else zero for i in range(n) for j in range(n)], (n, n))


def cho_solve(L: jax.Array, b: jax.Array) -> jax.Array:
    """``x = (L Lᵀ)⁻¹ b`` for ``b (n,)`` by forward and back substitution, unrolled."""
    n = L.shape[-1]
    if n > SCALAR_UNROLL_MAX_N:
        return _cho_solve_columns(L, b)
    Ls, bs = entries(L), entries(b)
    y = []
    for i in range(n):
        y.append(minus_dot(bs[i], Ls[i][:i], y) / Ls[i][i])
    x = [None] * n
    for i in reversed(range(n)):
        x[i] = minus_dot(y[i], [Ls[k][i] for k in range(i + 1, n)], x[i + 1 :]) / Ls[i][i]
    return assemble(x, (n,))


def back_substitute(R: jax.Array, y: jax.Array) -> jax.Array:
    """``x = R⁻¹ y`` for upper-triangular ``R (n, n)`` with a nonzero diagonal and
    ``y (n,)``, unrolled into scalar arithmetic (``n ≤ SCALAR_UNROLL_MAX_N``; row
    by row with vector operations above)."""
    n = R.shape[-1]
    if n > SCALAR_UNROLL_MAX_N:
        x = jnp.zeros_like(y)
        for i in reversed(range(n)):
            x = x.at[i].set((y[i] - jnp.sum(R[i] * x)) / R[i, i])
        return x
    Rs, ys = entries(R), entries(y)
    x = [None] * n
    for i in reversed(range(n)):
        x[i] = minus_dot(ys[i], Rs[i][i + 1 :], x[i + 1 :]) / Rs[i][i]
    return assemble(x, (n,))


def add_diagonal(Q: jax.Array, c: float | jax.Array) -> jax.Array:
    """``Q + c I`` (``Q`` itself when ``c`` is a Python 0)."""
    if isinstance(c, (int, float)) and c == 0:
        return Q
    return Q + c * jnp.eye(Q.shape[0], dtype=Q.dtype)


_F = TypeVar("_F", bound=Callable[..., Any])


def full_precision(fn: _F) -> _F:
    """Trace ``fn`` with every matrix product at full float32/float64 precision: on
    GPUs jax's default lets float32 products run in reduced-precision tensor-core
    formats, which wrecks the small, ill-conditioned systems of a QP (measured on
    an H200: 0.1 % of random arm controller solves passed the status check)."""

    @functools.wraps(fn)
    def wrapped(*args, **kwargs):
        with jax.default_matmul_precision("highest"):
            return fn(*args, **kwargs)

    return wrapped
