"""The certificate behind a solved level: how far its cost can be above the optimum.

For the level QP as posed (its task cost alone: no proximal or regularising term),

    minimize f(w) = ½wᵀQ₀w + qᵀw   s.t.   G w ≤ h,        Q₀ ⪰ 0 (possibly singular)

a feasible ``w`` and any multipliers ``z ≥ 0`` bound the optimum from below
through the Lagrangian ``L(w', z) = f(w') + zᵀ(Gw' − h)`` minimised over a box
``B`` that contains the feasible set (the rows with one nonzero entry, in
``x``). With ``Q = Q₀ + R`` the matrix the solver factors (``R ⪰ 0`` its
regularisation), ``r = Q₀w + q + Gᵀz``, ``y = Q⁻¹r`` and ``v = Ry``:

    L(w + d) − L(w) = yᵀQ₀d + ½dᵀQ₀d + vᵀd ≥ −½ yᵀQ₀y − Σ_j |v_j| e_j

where ``e_j`` is the box's extent from ``x`` in the direction that lowers
``v_j d_j``. Hence

    f(w) − f* ≤ zᵀ(h − Gw) + ½ yᵀQ₀y + Σ_j |v_j| e_j.

Along directions of curvature well above the regularisation ``v`` is
``O(R/λ)`` of the residual; along a direction without curvature, ``v`` is the
push of the rows on it and ``e_j`` the distance the optimum could lie away: a
far optimum (which the regularised problem does not reach) is not certified.
The push counts whatever its size where the extent is finite (a bound of
``1e12`` is a bound; ``inf`` is none), and above its rounding (10 eps of its
terms) where the coordinate has no bound: its rounding cannot be told from a
push there, and no bound could be certified otherwise. Toward a finite bound,
the part of the push within that rounding ``ρ_j``, ``Σ_j min(|v_j|, ρ_j) e_j``, is
left out where it is below the rounding of the cost itself, 10 eps of
``|qᵀw| + |wᵀQ₀w|``: a task of large data whose optimum costs about 0 (an
allocation that meets its wrench exactly, 5 of 8 thrust directions free
within their limits) is otherwise held back by the rounding of its gradient
across the box, and a far bound still counts (its rounding times the extent
is above the cost's). The bound is taken at ``z`` and at ``z`` on its active rows only
(an interior point's duals on rows far from their bounds add
``z_i (h_i − G_i w)`` though they hardly move ``w``); the smaller is kept.
"""

import jax
import jax.numpy as jnp

from qpjax.solver import linalg
from qpjax.solver.linalg import mtv, mv, vv


def box_of_rows(G: jax.Array, h: jax.Array) -> tuple[jax.Array, jax.Array]:
    """``(lo (n,), hi (n,))``: the bounds on each coordinate of ``x`` given by the
    rows ``G x ≤ h`` with exactly one nonzero entry (``±inf`` where none)."""
    single = jnp.sum(G != 0, axis=1) == 1
    up = single[:, None] & (G > 0)
    down = single[:, None] & (G < 0)
    ratio = h[:, None] / jnp.where(G != 0, G, 1.0)
    hi = jnp.min(jnp.where(up, ratio, jnp.inf), axis=0, initial=jnp.inf)
    lo = jnp.max(jnp.where(down, ratio, -jnp.inf), axis=0, initial=-jnp.inf)
    return lo, hi


def gap_bound(
    Q: jax.Array,
    R: jax.Array,
    L: jax.Array,
    q: jax.Array,
    G: jax.Array,
    h: jax.Array,
    w: jax.Array,
    s: jax.Array,
    z: jax.Array,
    lo: jax.Array,
    hi: jax.Array,
    x: jax.Array,
) -> jax.Array:
    """The bound of the module docstring at the feasible point ``w`` (``x`` the
    same point in the box's coordinates, ``s`` the slacks ``h − G w``) with
    multipliers ``z ≥ 0``. ``Q = Q₀ + R`` and ``L`` its Cholesky factor."""
    up = jnp.maximum(hi - x, 0.0)
    down = jnp.maximum(x - lo, 0.0)
    Q0 = Q - R
    eps = 10 * jnp.finfo(w.dtype).eps
    cost_scale = 1.0 + mv(jnp.abs(Q0), jnp.abs(w)) + jnp.abs(q)
    cost_rounding = eps * (jnp.abs(vv(q, w)) + jnp.abs(vv(w, mv(Q0, w))))

    def bound(z):
        r = mv(Q0, w) + q + mtv(G, z)
        y = linalg.cho_solve(L, r)
        v = mv(R, y)
        extent = jnp.where(v > 0, down, up)
        rounding = eps * (cost_scale + mtv(jnp.abs(G), jnp.abs(z)))
        # a coordinate without any bound: a push below rounding counts as none
        counted = jnp.isfinite(extent) | (jnp.abs(v) > rounding)
        push = jnp.where(counted, jnp.abs(v) * extent, 0.0)
        # toward a finite bound: the push within rounding, where the cost's own rounding covers it
        within = jnp.sum(jnp.where(jnp.isfinite(extent), jnp.minimum(jnp.abs(v), rounding) * extent, 0.0))
        within = jnp.where(within <= cost_rounding, within, 0.0)
        return vv(z, s) + 0.5 * vv(y, mv(Q0, y)) + jnp.sum(push) - within

    z = jnp.maximum(z, 0.0)
    # both multiplier sets in one traced bound (its solve batched over the two)
    both = jax.vmap(bound)(jnp.stack([z, jnp.where(z >= s, z, 0.0)]))
    return jax.lax.stop_gradient(jnp.min(both))
