"""The terms of a QP hierarchy: costs and constraints, as pytrees.

Every field is an array (traced); the *type* of a term and the shapes of its
arrays are the static structure of a hierarchy.

Shapes: ``x`` has ``n`` entries; a term has ``m`` rows.
"""

from typing import NamedTuple

import jax


class LeastSquares(NamedTuple):
    """Cost ``Σ_r weight_r (A x − b)_r²``.

    Attributes:
        A: ``(m, n)`` task Jacobian.
        b: ``(m,)`` task target.
        weight: scalar or ``(m,)``, ``≥ 0``; ``None`` (default) is 1 (and,
            not being a pytree leaf, needs no batch axis under ``vmap``).
    """

    A: jax.Array
    b: jax.Array
    weight: jax.Array | float | None = None


class Linear(NamedTuple):
    """Cost ``cᵀ x``. Allowed on the lowest level only: a level is frozen for the
    levels below through ``A x = A x*``, which a linear term does not have.

    Attributes:
        c: ``(n,)``.
    """

    c: jax.Array


class Inequality(NamedTuple):
    """Constraint ``G x ≤ h``. A row with ``h = +inf`` is no constraint (the
    hierarchy drops it, gradients included); a row of zeros with ``h ≥ 0`` is
    also always met.

    Attributes:
        G: ``(p, n)``.
        h: ``(p,)``.
    """

    G: jax.Array
    h: jax.Array


class Equality(NamedTuple):
    """Constraint ``C x = d``.

    Attributes:
        C: ``(q, n)``.
        d: ``(q,)``.
    """

    C: jax.Array
    d: jax.Array
