"""The fixed-iteration interior point of :mod:`qpjax.solver.ipm` as one Pallas kernel.

    minimize ½ xᵀQx + qᵀx   s.t.   G x ≤ h          Q (n, n) ≻ 0,  G (p, n)

for a batch of ``B`` levels at once: :func:`solve_batched` takes ``Q (B, n, n)``,
``q (B, n)``, ``G (B, p, n)``, ``h (B, p)`` and returns the :class:`~qpjax.solver.ipm.IPMState`
``x (B, n)``, ``s (B, p)``, ``z (B, p)`` that ``jax.vmap(ipm.solve)(Q, q, G, h,
iterations)`` returns (``tolerance=None``): CVXOPT's start, ``iterations``
Mehrotra predictor-corrector steps, and the iterate of least
:func:`~qpjax.solver.ipm.residual` (a NaN iterate never replaces a finite one).
The arithmetic is ipm.py's, step for step, with its constants and floors
(``STEP_FRACTION`` and the η switch at ``μ < 1e-2``, ``σ = ratio^SIGMA_POWER``
clipped to [0, 1], ``INIT_BOUND`` clipping of the start, ``_floor`` before each
step, ``_keep_positive`` after it); only the order of floating-point sums may differ.

One ``pallas_call`` does it all: its grid runs over blocks of ``block`` problems,
and each program loads its block, runs the start, a ``lax.fori_loop`` over the
steps and the least-residual selection, and writes ``x, s, z`` once.

Layout in the kernel. The batch is the last (lane) axis: every quantity of a
problem is a vector over the block's ``block`` problems (one problem per lane),
arranged as

* ``Q (n, n, block)``, ``q (n, block)``: read entry by entry, ``Q[i, j]`` a
  ``(block,)`` vector;
* ``G (n, p̂, block)`` (``G`` transposed: ``G[i]`` is column ``i`` of every problem's
  ``G``, a ``(p̂, block)`` tile), ``h, s, z (p̂, block)``;
* ``x`` a Python tuple of ``n`` ``(block,)`` vectors.

Everything over ``n`` is unrolled in Python (``n`` is static): ``G x = Σ_i G[i] x_i``,
``(Gᵀ v)_i = Σ_rows G[i] ∘ v``, ``H_ij = Q_ij + Σ_rows G[i] ∘ w ∘ G[j]``, and the
Cholesky factor and triangular solves entry by entry, as
:mod:`qpjax.solver.linalg` does up to ``SCALAR_UNROLL_MAX_N`` (here for every ``n``). The only array ops are
elementwise arithmetic, ``jnp.where``, broadcasting and reductions over the row
axis of a ``(p̂, block)`` tile, and the only memory ops are static-index loads
``ref[i]`` / ``ref[i, j]`` and stores: what Triton lowers.

Padding and masking. Triton needs every loaded or stored tile to have a
power-of-two size, so ``p`` is padded to ``p̂ = 2^⌈log₂ p⌉`` and the batch to a
multiple of ``block`` (a power of two); ``n`` is never a tile axis and is not
padded. Padded rows have ``G = 0`` and ``h = 1``, are excluded from every row
reduction (``sᵀz``, the residual's maxima, the start's shifts, the step ratios,
the centring ratio; ``μ = sᵀz / p`` divides by the true ``p``), and keep
``s = z = 1`` (so ``w = z/s`` is finite and, with ``G = 0``, adds nothing to ``H``).
Padded problems are ``Q = I``, ``q = 0``, ``G = 0``, ``h = 1``, and are dropped.

NaN. XLA's max and min propagate NaN; the Triton lowering's (``maxnumf`` /
``minnumf``, elementwise and in reductions) drop it. Every max, min and clip of
the kernel (the floors of ipm.py included) goes through helpers that return NaN
wherever XLA's would, under either semantics: a NaN in a problem's data gives
the NaN pattern of the XLA path, and a NaN iterate is never selected.

Why Triton and not Mosaic GPU: the work is tiny dense per-problem arithmetic
(7 … 20 variables, a few dozen rows) with no matrix product large enough for
tensor cores, elementwise over a block of lanes (one problem per lane) with
reductions over rows; Triton's block programming model with its automatic
layouts fits that, while Mosaic GPU is built around warpgroup matrix products
and explicitly staged shared-memory pipelines. Mosaic GPU is ``pallas_call``'s
default GPU lowering in this jax (``jax_pallas_use_mosaic_gpu``), so the call
passes ``pallas.triton.CompilerParams``, which selects Triton.

Use from the library. :func:`solve` has ``ipm.solve``'s single-problem signature
(``tolerance=None``); under ``jax.vmap`` (nested or not, with any mix of batched
and unbatched arguments) it runs :func:`solve_batched` once over the whole
batch, unbatched it runs it with ``B = 1``. A ``backend="pallas"`` of
:mod:`qpjax.solver.qp` calls ``pallas_ipm.solve(Q, q, G, h, iterations)`` where
``_solve_ipm`` and ``_solve_ipm_fwd`` call ``ipm.solve``; the gradient stays
``_solve_ipm_bwd``'s implicit KKT adjoint, which needs only the forward iterate
(``solve`` itself has no derivative rule: differentiate it only inside such a
``custom_vjp``).
"""

import functools
from typing import NamedTuple

import jax
import jax.numpy as jnp
from jax.experimental import pallas as pl
from jax.experimental.pallas import triton as pltriton

from qpjax.errors import ConfigurationError, ShapeError
from qpjax.solver import ipm
from qpjax.solver.ipm import INIT_BOUND, SIGMA_POWER, STEP_FRACTION, IPMState
from qpjax.solver.linalg import SCALAR_UNROLL_MAX_N, _dot

# Interpret the kernel (run its body as ordinary jax ops) instead of lowering it
# to Triton. None: interpret exactly when the default backend is not a GPU.
INTERPRET: bool | None = None

BLOCK = 32  # problems per program (lanes), a power of two
NUM_WARPS = 1  # Triton warps per program


def _next_power_of_2(k: int) -> int:
    return 1 << max(k - 1, 0).bit_length()


class _Level(NamedTuple):
    """One block of problems in the kernel layout (module docstring)."""

    Q: tuple  # (n × n) of (block,)
    q: tuple  # n of (block,)
    G: tuple  # n of (p̂, block): the columns of G
    h: jax.Array  # (p̂, block)
    valid: jax.Array  # (p̂, block) bool: the real rows
    p: int  # the number of real rows


# ---- max, min and row reductions with XLA's NaN semantics (module docstring, NaN) ----


def _keep_nan(v, out):
    """``out``, but NaN where ``v`` is NaN."""
    return jnp.where(jnp.isnan(v), v, out)


def _maximum(a, b):
    return _keep_nan(a, _keep_nan(b, jnp.maximum(a, b)))


def _minimum(a, b):
    return _keep_nan(a, _keep_nan(b, jnp.minimum(a, b)))


def _clip(v, lo, hi):
    return _keep_nan(v, jnp.minimum(jnp.maximum(v, lo), hi))


def _floor(v):
    return _keep_nan(v, ipm._floor(v))


def _keep_positive(v):
    return _keep_nan(v, ipm._keep_positive(v))


def _row_nan(lv: _Level, v):
    """NaN in the lanes with a NaN on a real row, else 0 (a sum: no NaN semantics to differ)."""
    return jnp.sum(jnp.where(lv.valid & jnp.isnan(v), v, 0.0), axis=0)


def _row_sum(lv: _Level, v):
    return jnp.sum(jnp.where(lv.valid, v, 0.0), axis=0)


def _row_max(lv: _Level, v):
    return _keep_nan(_row_nan(lv, v), jnp.max(jnp.where(lv.valid, v, -jnp.inf), axis=0))


def _row_min(lv: _Level, v):
    return _keep_nan(_row_nan(lv, v), jnp.min(jnp.where(lv.valid, v, jnp.inf), axis=0))


def _max_step(lv: _Level, v, dv):
    """Largest ``α ≤ 1`` with ``v + α dv ≥ 0`` on the real rows (``ipm._max_step``)."""
    ratio = jnp.where(dv < 0, -v / jnp.where(dv < 0, dv, -1.0), jnp.inf)
    return _minimum(1.0, _row_min(lv, ratio))


def _pad_rows(lv: _Level, v):
    """``v`` on the real rows, 1 on the padded ones."""
    return jnp.where(lv.valid, v, 1.0)


# ---- the linear algebra, over tuples of lane vectors ----------------------------


def _gx(G, x):
    """``G x (p̂, block)`` from the columns ``G[i]`` and the entries ``x_i``."""
    out = G[0] * x[0][None, :]
    for Gi, xi in zip(G[1:], x[1:]):
        out = out + Gi * xi[None, :]
    return out


def _gtv(G, v):
    """``Gᵀ v``: ``n`` lane vectors (padded rows of ``G`` are 0)."""
    return tuple(jnp.sum(Gi * v, axis=0) for Gi in G)


def _qx(Q, x):
    return tuple(_dot(row, x) for row in Q)


def _cholesky(H):
    """Lower factor of ``H`` (rows of lane vectors; entries above the diagonal unused),
    the arithmetic of :func:`qpjax.solver.linalg.cholesky` (a pivot below ``tiny`` is
    ``tiny``; by a reciprocal up to ``SCALAR_UNROLL_MAX_N``, a division above)."""
    n = len(H)
    tiny = jnp.finfo(H[0][0].dtype).tiny
    L = [[None] * n for _ in range(n)]
    for j in range(n):
        pivot = jnp.sqrt(_maximum(H[j][j] - _dot(L[j][:j], L[j][:j]), tiny))
        L[j][j] = pivot
        inv = 1.0 / pivot
        for i in range(j + 1, n):
            v = H[i][j] - _dot(L[i][:j], L[j][:j])
            L[i][j] = v * inv if n <= SCALAR_UNROLL_MAX_N else v / pivot
    return L


def _cho_solve(L, b):
    """``(L Lᵀ)⁻¹ b`` by forward and back substitution."""
    n = len(L)
    y = []
    for i in range(n):
        y.append((b[i] - _dot(L[i][:i], y)) / L[i][i])
    x = [None] * n
    for i in reversed(range(n)):
        x[i] = (y[i] - _dot([L[k][i] for k in range(i + 1, n)], x[i + 1 :])) / L[i][i]
    return tuple(x)


def _hessian(lv: _Level, w):
    """``Q + Gᵀ diag(w) G`` (lower triangle; rows of lane vectors)."""
    n = len(lv.q)
    return [
        [lv.Q[i][j] + jnp.sum(lv.G[i] * (w * lv.G[j]), axis=0) if j <= i else None for j in range(n)] for i in range(n)
    ]


# ---- the interior point, as ipm.py -------------------------------------------------


def _residual(lv: _Level, x, s, z):
    """:func:`qpjax.solver.ipm.residual` per lane."""
    r_x = [a + b + c for a, b, c in zip(_qx(lv.Q, x), lv.q, _gtv(lv.G, z))]
    r_z = _gx(lv.G, x) + s - lv.h
    out = jnp.abs(r_x[0])
    for r in r_x[1:]:
        out = _maximum(out, jnp.abs(r))
    out = _maximum(out, _row_max(lv, jnp.abs(r_z)))
    return _maximum(out, _row_sum(lv, s * z) / lv.p)


def _initialize(lv: _Level):
    """The start of :func:`qpjax.solver.ipm.solve` per lane."""
    h_c = _clip(lv.h, -INIT_BOUND, INIT_BOUND)
    x = _cho_solve(_cholesky(_hessian(lv, 1.0)), [-qi + gi for qi, gi in zip(lv.q, _gtv(lv.G, h_c))])
    Gx = _gx(lv.G, x)
    r = Gx - lv.h
    shift_s = _row_max(lv, r)[None, :]
    s = jnp.where(shift_s < 0, -r, -r + 1.0 + shift_s)
    r_c = Gx - h_c
    shift_z = -_row_min(lv, r_c)[None, :]
    z = jnp.where(shift_z >= 0, r_c + 1.0 + shift_z, r_c)
    return x, _pad_rows(lv, _keep_positive(s)), _pad_rows(lv, _keep_positive(z))


def _reduced_solve(lv: _Level, s, z, L, r_x, r_s, r_z):
    """:func:`qpjax.solver.ipm.reduced_solve`."""
    t = (r_s - z * r_z) / s
    dx = _cho_solve(L, [-a + b for a, b in zip(r_x, _gtv(lv.G, t))])
    ds = -r_z - _gx(lv.G, dx)
    dz = -(r_s + z * ds) / s
    return dx, ds, dz


def _step(lv: _Level, x, s, z):
    """One predictor-corrector step: :func:`qpjax.solver.ipm._step` per lane."""
    s, z = _floor(s), _floor(z)
    r_x = [a + b + c for a, b, c in zip(_qx(lv.Q, x), lv.q, _gtv(lv.G, z))]
    r_z = _gx(lv.G, x) + s - lv.h
    L = _cholesky(_hessian(lv, z / s))
    # predictor (affine scaling)
    dx_a, ds_a, dz_a = _reduced_solve(lv, s, z, L, r_x, s * z, r_z)
    alpha_a = _minimum(_max_step(lv, s, ds_a), _max_step(lv, z, dz_a))[None, :]
    sz = _row_sum(lv, s * z)
    mu = sz / lv.p
    centred = _row_sum(lv, (s + alpha_a * ds_a) * (z + alpha_a * dz_a))
    sigma = _clip((centred / _maximum(sz, jnp.finfo(sz.dtype).tiny)) ** SIGMA_POWER, 0.0, 1.0)
    # corrector (same factor)
    r_s = s * z + ds_a * dz_a - (sigma * mu)[None, :]
    dx, ds, dz = _reduced_solve(lv, s, z, L, r_x, r_s, r_z)
    eta = jnp.where(mu < 1e-2, 0.99, STEP_FRACTION)
    alpha = eta * _minimum(_max_step(lv, s, ds), _max_step(lv, z, dz))
    x = tuple(xi + alpha * di for xi, di in zip(x, dx))
    s = _pad_rows(lv, _keep_positive(s + alpha[None, :] * ds))
    z = _pad_rows(lv, _keep_positive(z + alpha[None, :] * dz))
    return x, s, z


def _select(better, new, old):
    """``new`` in the lanes where ``better``, else ``old`` (per state component)."""
    x_n, s_n, z_n = new
    x_o, s_o, z_o = old
    return (
        tuple(jnp.where(better, a, b) for a, b in zip(x_n, x_o)),
        jnp.where(better[None, :], s_n, s_o),
        jnp.where(better[None, :], z_n, z_o),
    )


# ---- the kernel ----------------------------------------------------------------------


def _load(Q_ref, q_ref, G_ref, h_ref, p: int) -> _Level:
    """The program's block of problems, read from its refs (module docstring's layout)."""
    n = q_ref.shape[0]
    h = h_ref[...]
    valid = jax.lax.broadcasted_iota(jnp.int32, h.shape, 0) < p
    return _Level(
        Q=tuple(tuple(Q_ref[i, j] for j in range(n)) for i in range(n)),
        q=tuple(q_ref[i] for i in range(n)),
        G=tuple(G_ref[i] for i in range(n)),
        h=h,
        valid=valid,
        p=p,
    )


def _kernel(Q_ref, q_ref, G_ref, h_ref, x_ref, s_ref, z_ref, *, p: int, iterations: int):
    """One program: the start, ``iterations`` steps and the least-residual iterate of
    its block, written to ``x_ref (n, block)``, ``s_ref, z_ref (p̂, block)``."""
    load = lambda: _load(Q_ref, q_ref, G_ref, h_ref, p)  # re-read inside the loop, not carried
    lv = load()
    state = _initialize(lv)
    r0 = _residual(lv, *state)
    r0 = jnp.where(jnp.isfinite(r0), r0, jnp.inf)

    def body(_, carry):
        lv = load()
        st, best, best_r = carry
        st = _step(lv, *st)
        r = _residual(lv, *st)
        better = r <= best_r  # NaN compares False: a NaN iterate never replaces a finite one
        return st, _select(better, st, best), jnp.where(better, r, best_r)

    _, (x, s, z), _ = jax.lax.fori_loop(0, iterations, body, (state, state, r0))
    for i, xi in enumerate(x):
        x_ref[i] = xi
    s_ref[...] = s
    z_ref[...] = z


# ---- the batched call ------------------------------------------------------------------


def _pad_problems(Q, q, G, h, p_pad: int, B_pad: int):
    """Kernel layout (module docstring): padded rows ``G = 0, h = 1``, padded
    problems ``Q = I, q = 0, G = 0, h = 1``; batch last."""
    B, p, n = G.shape
    eye = jnp.broadcast_to(jnp.eye(n, dtype=Q.dtype), (B_pad - B, n, n))
    Q = jnp.concatenate([Q, eye], axis=0)
    q = jnp.pad(q, ((0, B_pad - B), (0, 0)))
    G = jnp.pad(G, ((0, B_pad - B), (0, p_pad - p), (0, 0)))
    h = jnp.pad(h, ((0, B_pad - B), (0, p_pad - p)), constant_values=1.0)
    return jnp.transpose(Q, (1, 2, 0)), q.T, jnp.transpose(G, (2, 1, 0)), h.T


def solve_batched(
    Q: jax.Array,
    q: jax.Array,
    G: jax.Array,
    h: jax.Array,
    iterations: int,
    *,
    block: int | None = None,
    num_warps: int | None = None,
    interpret: bool | None = None,
) -> IPMState:
    """``jax.vmap(ipm.solve)(Q, q, G, h, iterations)`` (``tolerance=None``) by one
    ``pallas_call`` over blocks of ``block`` problems.

    Args:
        Q: ``(B, n, n)`` symmetric positive definite, q: ``(B, n)``, G: ``(B, p, n)``,
            h: ``(B, p)``, ``p ≥ 1``, one float dtype.
        iterations: predictor-corrector steps (static).
        block: problems per program, a power of two (None: :data:`BLOCK`).
        num_warps: Triton warps per program (None: :data:`NUM_WARPS`).
        interpret: run the kernel body as jax ops (None: :data:`INTERPRET`, and
            if that is None, when the default backend is not a GPU).

    Returns:
        ``IPMState(x (B, n), s (B, p), z (B, p))``.
    """
    B, p, n = G.shape
    block = BLOCK if block is None else block
    num_warps = NUM_WARPS if num_warps is None else num_warps
    if block < 1 or block & (block - 1):
        raise ConfigurationError(f"block must be a power of two, got {block}")
    if p < 1:
        raise ShapeError("solve_batched needs at least one inequality row")
    if interpret is None:
        interpret = INTERPRET if INTERPRET is not None else jax.default_backend() != "gpu"
    dtype = jnp.result_type(Q, q, G, h)
    Q, q, G, h = (jnp.asarray(a, dtype) for a in (Q, q, G, h))
    if B == 0:
        return IPMState(jnp.zeros((0, n), dtype), jnp.zeros((0, p), dtype), jnp.zeros((0, p), dtype))
    p_pad, B_pad = _next_power_of_2(p), -(-B // block) * block
    Qk, qk, Gk, hk = _pad_problems(Q, q, G, h, p_pad, B_pad)
    lanes = lambda *lead: pl.BlockSpec((*lead, block), lambda b: (*(0 for _ in lead), b))
    x, s, z = pl.pallas_call(
        functools.partial(_kernel, p=p, iterations=iterations),
        out_shape=(
            jax.ShapeDtypeStruct((n, B_pad), dtype),
            jax.ShapeDtypeStruct((p_pad, B_pad), dtype),
            jax.ShapeDtypeStruct((p_pad, B_pad), dtype),
        ),
        grid=(B_pad // block,),
        in_specs=[lanes(n, n), lanes(n), lanes(n, p_pad), lanes(p_pad)],
        out_specs=(lanes(n), lanes(p_pad), lanes(p_pad)),
        compiler_params=pltriton.CompilerParams(num_warps=num_warps, num_stages=1),
        interpret=interpret,
        name="qpjax_ipm",
    )(Qk, qk, Gk, hk)
    return IPMState(x.T[:B], s.T[:B, :p], z.T[:B, :p])


# ---- the single-problem entry point ----------------------------------------------------


@functools.cache
def _solver(iterations: int, block: int, num_warps: int, interpret: bool | None):
    """``(one, many)``: ``ipm.solve``-like functions of one problem and of a leading
    batch of problems, each ``custom_vmap``-ed so that ``vmap`` of either becomes one
    :func:`solve_batched` call over the flattened batch."""
    run = functools.partial(solve_batched, iterations=iterations, block=block, num_warps=num_warps, interpret=interpret)

    def broadcast(axis_size, in_batched, args):
        return [a if b else jnp.broadcast_to(a, (axis_size, *a.shape)) for a, b in zip(args, in_batched)]

    @jax.custom_batching.custom_vmap
    def many(Q, q, G, h):
        return run(Q, q, G, h)

    @many.def_vmap
    def _many_vmap(axis_size, in_batched, Q, q, G, h):
        # (axis_size, B, ...) → (axis_size·B, ...), solved through `many` so that a further vmap merges again
        args = broadcast(axis_size, in_batched, (Q, q, G, h))
        B = args[0].shape[1]
        out = many(*(a.reshape(axis_size * B, *a.shape[2:]) for a in args))
        out = IPMState(*(a.reshape(axis_size, B, *a.shape[1:]) for a in out))
        return out, IPMState(True, True, True)

    @jax.custom_batching.custom_vmap
    def one(Q, q, G, h):
        return IPMState(*(a[0] for a in many(Q[None], q[None], G[None], h[None])))

    @one.def_vmap
    def _one_vmap(axis_size, in_batched, Q, q, G, h):
        return many(*broadcast(axis_size, in_batched, (Q, q, G, h))), IPMState(True, True, True)

    return one, many


def solve(
    Q: jax.Array,
    q: jax.Array,
    G: jax.Array,
    h: jax.Array,
    iterations: int,
    *,
    block: int | None = None,
    num_warps: int | None = None,
    interpret: bool | None = None,
) -> IPMState:
    """``ipm.solve(Q, q, G, h, iterations)`` (``tolerance=None``) for ONE problem
    (``Q (n, n)``, ``q (n,)``, ``G (p, n)``, ``h (p,)``) by the kernel: under
    ``jax.vmap`` (nested too; unbatched arguments are broadcast) the whole batch
    is one :func:`solve_batched` call; unbatched, a batch of one."""
    dtype = jnp.result_type(Q, q, G, h)
    block = BLOCK if block is None else block
    num_warps = NUM_WARPS if num_warps is None else num_warps
    one, _ = _solver(iterations, block, num_warps, interpret)
    return one(*(jnp.asarray(a, dtype) for a in (Q, q, G, h)))
