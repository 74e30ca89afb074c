"""A fixed-iteration primal-dual interior point for many small dense QPs.

    minimize ½ xᵀQx + qᵀx   s.t.   G x ≤ h          Q (n, n) ≻ 0,  G (p, n)

Mehrotra's predictor-corrector (the method of qpax's explicit backend and of
CVXOPT), written for what a controller's level QP is: a few variables
(n = 7 … 20), a few dozen rows, thousands of problems at once under ``vmap``.
Every step is elementwise arithmetic and small sums over the static sizes; the
Cholesky factor of the reduced KKT matrix ``H = Q + Gᵀ diag(z/s) G`` and the two
triangular solves are unrolled over ``n``, so there is no LAPACK / cuSOLVER call
(batched calls of those on 7 × 7 matrices cost more in dispatch than in
arithmetic) and XLA fuses a whole iteration over the batch into a few loops.
``benchmarks/peers.py`` times it beside qpax on the same QP and in the same
controllers (rows ``qpjax-2L`` and ``qpjax-2L (qpax backend)``).

Each of the ``iterations`` steps (fixed count: every problem of a batch does the
same work, nothing waits for the slowest lane):

1. residuals ``r_x = Qx + q + Gᵀz``, ``r_z = Gx + s − h``, ``μ = sᵀz / p``;
2. predictor: the Newton step of the KKT conditions with ``s∘z → 0``;
3. centring ``σ = ((s + α ds)ᵀ(z + α dz) / sᵀz)³`` at the predictor's step ``α``;
4. corrector: the same factor, right-hand side ``s∘z + ds∘dz − σμ``;
5. step ``η ×`` the largest that keeps ``s, z > 0`` (at most 1): ``η = 0.95``
   while the mean complementarity is above 1e-2, 0.99 below.

The iterate returned is the one of least :func:`residual` seen: in float32 a
nearly flat cost direction with an active bound can make the last iterates
cycle (measured on Panda pose levels: residual 1e-4 → 4e-2 → 2e-3 → 5e-4 with
period 4), and the last iterate is then not the best one.

:func:`centre` runs Newton steps towards ``s∘z = κ`` (the relaxed point at
which :mod:`qpjax.solver.qp` takes implicit gradients), and :func:`kkt_factor` /
:func:`reduced_solve` are the linear algebra the backward pass reuses.
"""

from typing import NamedTuple

import jax
import jax.numpy as jnp

from qpjax.solver.linalg import cho_solve, cholesky, mtv, mv


class IPMState(NamedTuple):
    """Primal ``x (n,)``, slack ``s (p,)``, dual ``z (p,)`` (``s, z > 0``)."""

    x: jax.Array
    s: jax.Array
    z: jax.Array


def kkt_factor(Q: jax.Array, G: jax.Array, s: jax.Array, z: jax.Array) -> tuple[jax.Array, jax.Array]:
    """``(w, L)``: ``w = z/s (p,)`` and the Cholesky factor of ``H = Q + Gᵀ diag(w) G``."""
    w = z / s
    H = Q + jnp.sum(G[:, :, None] * (w[:, None] * G)[:, None, :], axis=0)
    return w, cholesky(H)


def reduced_solve(
    G: jax.Array,
    s: jax.Array,
    z: jax.Array,
    w: jax.Array,
    L: jax.Array,
    r_x: jax.Array,
    r_s: jax.Array,
    r_z: jax.Array,
) -> tuple[jax.Array, jax.Array, jax.Array]:
    """Newton step ``(dx, ds, dz)`` of the linearised KKT system

        Q dx + Gᵀ dz = −r_x,   z∘ds + s∘dz = −r_s,   G dx + ds = −r_z

    by the reduced system ``H dx = −r_x + Gᵀ((r_s − z∘r_z)/s)``."""
    dx = cho_solve(L, -r_x + mtv(G, (r_s - z * r_z) / s))
    ds = -r_z - mv(G, dx)
    dz = -(r_s + z * ds) / s
    return dx, ds, dz


def _max_step(v, dv):
    """Largest ``α ≤ 1`` with ``v + α dv ≥ 0``."""
    ratio = jnp.where(dv < 0, -v / jnp.where(dv < 0, dv, -1.0), jnp.inf)
    return jnp.minimum(1.0, jnp.min(ratio, initial=jnp.inf))


def _keep_positive(v):
    # float32 steps can round a slack or dual to 0; z/s must stay finite
    return jnp.maximum(v, 1e3 * jnp.finfo(v.dtype).tiny)


SIGMA_POWER = 3  # Mehrotra's centring exponent
# Fraction of the largest positive step taken while the mean complementarity is
# above 1e-2 (0.99 below). At 0.99 throughout, the iterates of a level with one
# free direction between two opposite bounds bounced from bound to bound for
# ~18 of 20 iterations (servo arm, posture level); at 0.95 the same level
# converges in 20, and every level of 1024 2-level Panda controllers is solved.
STEP_FRACTION = 0.95
FLOOR_F32 = 1e-5


def _floor(v):
    """Slacks and duals floored before a step, so that ``z/s`` and ``cond(H)`` stay
    within reach of the Cholesky factorisation: at ``√eps`` in float64 (as qpax
    does), at ``FLOOR_F32 = 1e-5`` in float32. (At float32's ``√eps = 3.4e-4`` an
    active bound's slack cannot fall below ~1e-4, which left level costs 1 %
    off the optimum at a residual of 1e-4 on Panda pose levels; at 1e-5 the
    residual reaches 3e-6.)"""
    eps = jnp.finfo(v.dtype).eps
    return jnp.maximum(v, FLOOR_F32 if jnp.finfo(v.dtype).bits <= 32 else jnp.sqrt(eps))


# Bounds beyond this (rows of unit max-norm, cost normalized) do not pull the start:
# a bound of 1e8 pulled x to ~1e7 along directions without curvature, and made
# every dual start at ~1e8 (CVXOPT's shift is the largest residual).
INIT_BOUND = 1e3


def _start(G: jax.Array, h: jax.Array, h_c: jax.Array, x: jax.Array) -> IPMState:
    """CVXOPT's shift of the start's residual ``Gx − h`` (``Gx − h_c`` for ``z``)
    into the positive orthant: ``s`` and ``z``."""
    r = mv(G, x) - h
    shift_s = jnp.max(r)  # = −min(−r)
    s = jnp.where(shift_s < 0, -r, -r + 1.0 + shift_s)
    r_c = mv(G, x) - h_c
    shift_z = -jnp.min(r_c)
    z = jnp.where(shift_z >= 0, r_c + 1.0 + shift_z, r_c)
    return IPMState(x, _keep_positive(s), _keep_positive(z))


def _step(Q, q, G, h, h_c, state: IPMState, start: jax.Array) -> IPMState:
    """One predictor-corrector step from ``state``; where ``start`` (traced), from
    the placeholder ``x = 0, s = z = 1`` instead, the start of :func:`solve`: its
    factor is then the start's ``Q + GᵀG`` (``w = 1``) and its predictor's
    right-hand side the start's ``−q + Gᵀh_c``, so that one traced factorisation
    serves both."""
    x, s, z = state
    s, z = _floor(s), _floor(z)
    p = s.shape[0]
    r_x = mv(Q, x) + q + mtv(G, z)
    r_z = mv(G, x) + s - h
    w, L = kkt_factor(Q, G, s, z)
    # predictor (affine scaling): dx_a = H⁻¹(−r_x + Gᵀ((s∘z − z∘r_z)/s))
    dx_a = cho_solve(L, -jnp.where(start, q, r_x) + mtv(G, jnp.where(start, h_c, (s * z - z * r_z) / s)))
    ds_a = -r_z - mv(G, dx_a)
    dz_a = -(s * z + z * ds_a) / s
    alpha_a = jnp.minimum(_max_step(s, ds_a), _max_step(z, dz_a))
    sz = jnp.sum(s * z)
    mu = sz / p
    sigma = (
        jnp.sum((s + alpha_a * ds_a) * (z + alpha_a * dz_a)) / jnp.maximum(sz, jnp.finfo(sz.dtype).tiny)
    ) ** SIGMA_POWER
    sigma = jnp.clip(sigma, 0.0, 1.0)
    # corrector (same factor)
    dx, ds, dz = reduced_solve(G, s, z, w, L, r_x, s * z + ds_a * dz_a - sigma * mu, r_z)
    eta = jnp.where(mu < 1e-2, 0.99, STEP_FRACTION)  # the last steps as long as they can be
    alpha = eta * jnp.minimum(_max_step(s, ds), _max_step(z, dz))
    stepped = IPMState(x + alpha * dx, _keep_positive(s + alpha * ds), _keep_positive(z + alpha * dz))
    return jax.tree.map(lambda a, b: jnp.where(start, a, b), _start(G, h, h_c, dx_a), stepped)


def residual(Q: jax.Array, q: jax.Array, G: jax.Array, h: jax.Array, state: IPMState) -> jax.Array:
    """``max(‖Qx + q + Gᵀz‖∞, ‖Gx + s − h‖∞, sᵀz / p)``: the stopping measure."""
    x, s, z = state
    r_x = mv(Q, x) + q + mtv(G, z)
    r_z = mv(G, x) + s - h
    return jnp.maximum(jnp.maximum(jnp.max(jnp.abs(r_x)), jnp.max(jnp.abs(r_z))), jnp.sum(s * z) / s.shape[0])


def solve(
    Q: jax.Array, q: jax.Array, G: jax.Array, h: jax.Array, iterations: int, tolerance: float | None = None
) -> IPMState:
    """Predictor-corrector steps from CVXOPT's start.

    The start: ``x`` minimises ``½xᵀQx + qᵀx + ½|Gx − h_c|²`` with
    ``h_c = clip(h, ±INIT_BOUND)``, then the residual ``Gx − h`` (``Gx − h_c``
    for ``z``) shifted into the positive orthant for ``s`` and ``z``. It is the
    loop's first pass (:func:`_step` with ``start``), so the loop body is the
    only interior-point code traced.

    Args:
        Q: ``(n, n)`` positive definite, q: ``(n,)``, G: ``(p, n)``, h: ``(p,)``, ``p ≥ 1``.
        iterations: the exact number of steps (static) when ``tolerance`` is None,
            else the most. The iterate of least residual is returned, the start
            included: a NaN iterate never replaces a finite one.
        tolerance: stop once :func:`residual` is below it. Under ``vmap`` the loop
            then runs until the slowest problem stops (finished ones stay put).
    """
    h_c = jnp.clip(h, -INIT_BOUND, INIT_BOUND)
    dtype = jnp.result_type(Q)
    n, p = G.shape[1], G.shape[0]
    placeholder = IPMState(jnp.zeros((n,), dtype), jnp.ones((p,), dtype), jnp.ones((p,), dtype))

    def body(k, carry):
        st, best, best_r = carry
        st = _step(Q, q, G, h, h_c, st, k == 0)
        r = residual(Q, q, G, h, st)
        # NaN compares False: a NaN iterate never replaces a finite one (the start is kept whatever it is)
        better = (r <= best_r) | (k == 0)
        best = jax.tree.map(lambda a, b: jnp.where(better, a, b), st, best)
        r = jnp.where((k == 0) & ~jnp.isfinite(r), jnp.inf, r)
        return st, best, jnp.where(better, r, best_r)

    carry = (placeholder, placeholder, jnp.full((), jnp.inf, dtype))
    if tolerance is None:
        return jax.lax.fori_loop(0, iterations + 1, body, carry)[1]

    def cond(c):
        k, (_, _, best_r) = c
        return (k == 0) | ((k <= iterations) & (best_r > tolerance))

    return jax.lax.while_loop(cond, lambda c: (c[0] + 1, body(c[0], c[1])), (0, carry))[1][1]


def centre(
    Q: jax.Array, q: jax.Array, G: jax.Array, h: jax.Array, state: IPMState, kappa: float, iterations: int
) -> IPMState:
    """Newton steps from ``state`` towards the central-path point ``s∘z = κ``
    (damped to keep ``s, z > 0``): the relaxed solution whose implicit
    derivatives are smooth across active bounds."""

    def step(_, st):
        x, s, z = st
        s, z = _floor(s), _floor(z)
        r_x = mv(Q, x) + q + mtv(G, z)
        r_z = mv(G, x) + s - h
        w, L = kkt_factor(Q, G, s, z)
        dx, ds, dz = reduced_solve(G, s, z, w, L, r_x, s * z - kappa, r_z)
        alpha = 0.99 * jnp.minimum(_max_step(s, ds), _max_step(z, dz))
        return IPMState(x + alpha * dx, _keep_positive(s + alpha * ds), _keep_positive(z + alpha * dz))

    return jax.lax.fori_loop(0, iterations, step, state)
