"""Rotations: NaN-safe log map of rotation matrices (jnp.where on both sides)."""

import jax
import jax.numpy as jnp


def matrix_to_quaternion(R: jax.Array) -> jax.Array:
    """``(3, 3)`` rotation → unit quaternion ``[w, x, y, z]`` with ``w ≥ 0`` (Shepperd)."""
    m00, m11, m22 = R[0, 0], R[1, 1], R[2, 2]
    tr = m00 + m11 + m22
    cands = jnp.stack(
        [
            jnp.stack([1 + tr, R[2, 1] - R[1, 2], R[0, 2] - R[2, 0], R[1, 0] - R[0, 1]]),
            jnp.stack([R[2, 1] - R[1, 2], 1 + m00 - m11 - m22, R[0, 1] + R[1, 0], R[0, 2] + R[2, 0]]),
            jnp.stack([R[0, 2] - R[2, 0], R[0, 1] + R[1, 0], 1 - m00 + m11 - m22, R[1, 2] + R[2, 1]]),
            jnp.stack([R[1, 0] - R[0, 1], R[0, 2] + R[2, 0], R[1, 2] + R[2, 1], 1 - m00 - m11 + m22]),
        ]
    )
    k = jnp.argmax(jnp.stack([tr, m00, m11, m22]))
    q = cands[k]
    q = q / jnp.linalg.norm(q)
    return jnp.where(q[0] < 0, -q, q)


def log(R: jax.Array) -> jax.Array:
    """Rotation vector ``θ u`` of ``R`` (``θ ∈ [0, π]``), finite for every input."""
    q = matrix_to_quaternion(R)
    v = q[1:]
    s = jnp.linalg.norm(v)
    angle = 2.0 * jnp.arctan2(s, q[0])
    small = s < 1e-7
    safe_s = jnp.where(small, 1.0, s)
    # θ/s → 2/w as s → 0
    scale = jnp.where(small, 2.0 / jnp.maximum(q[0], 0.5), angle / safe_s)
    return scale * v


# a quaternion shorter than this is no rotation (a zero or unset target)
MIN_QUATERNION_NORM = 1e-6


def quaternion_valid(q: jax.Array) -> jax.Array:
    """Whether ``q`` is a quaternion (finite, norm above ``MIN_QUATERNION_NORM``)."""
    return jnp.all(jnp.isfinite(q)) & (jnp.sum(q * q) > MIN_QUATERNION_NORM**2)


def quaternion_to_matrix(q: jax.Array) -> jax.Array:
    """Quaternion ``[w, x, y, z]`` (MuJoCo's order; normalized here) → ``(3, 3)``.
    One that is not :func:`quaternion_valid` gives the identity, with a zero
    gradient (callers flag it: it is no target)."""
    valid = quaternion_valid(q)
    q = jnp.where(valid, q, jnp.asarray([1.0, 0.0, 0.0, 0.0], q.dtype))
    q = q / jnp.sqrt(jnp.sum(q * q))
    w, x, y, z = q[0], q[1], q[2], q[3]
    return jnp.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
            [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
            [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
        ]
    )


def skew(v: jax.Array) -> jax.Array:
    """``[v]×`` with ``skew(a) @ b = a × b``."""
    return jnp.array([[0.0, -v[2], v[1]], [v[2], 0.0, -v[0]], [-v[1], v[0], 0.0]], dtype=v.dtype)
