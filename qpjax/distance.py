"""Signed distance between two convex geoms, with witness points and normal, as
C MuJoCo's ``mj_geomDistance`` defines them: ``d > 0`` the gap between the
surfaces, ``d < 0`` the depth of penetration; ``point_a`` on geom ``a``'s
surface, ``point_b`` on ``b``'s, and ``normal`` the unit direction from ``a``
to ``b`` along which ``d`` is measured (``point_b − point_a = d · normal``).

A geom is a *core* swept by a sphere of ``radius``: a sphere is a point, a
capsule a segment, a box, an ellipsoid, a cylinder and a convex mesh their own
solid, each with radius 0. The distance between cores is closed form for a
point or a segment against a point, a segment or a box, and otherwise comes
from GJK (Gilbert–Johnson–Keerthi) on their support functions
``s(u) = argmax_{x ∈ core} uᵀx``; the geoms' distance is that minus the two
radii. So shallow penetration of a sphere or capsule is exact; where the cores
themselves overlap (deep penetration, or two boxes touching) the depth is
reported as ``−(r_a + r_b)`` along the line between the geoms' centres, a
bound, not the penetration depth. A plane is the half-space below its ``z = 0``
(as in MuJoCo); its distance to a geom is closed form.

MJX's colliders are not used for this: they are contact generators, and its
convex ones (box, mesh) report ``dist = 1`` for every separated pair.

Derivatives: GJK runs on values only (``stop_gradient``); ``distance`` is then
re-evaluated as ``normalᵀ(p_b − p_a) − r_a − r_b`` with the core witness points
fixed on their geoms, which is its exact first derivative with respect to the
geoms' poses (the witness points' motion along the surfaces is second order).
"""

from itertools import combinations
from typing import NamedTuple

import jax
import jax.numpy as jnp
import mujoco
import numpy as np

from qpjax.errors import ConfigurationError, ModelError

POINT, SEGMENT, BOX, ELLIPSOID, CYLINDER, MESH, PLANE = (
    "point",
    "segment",
    "box",
    "ellipsoid",
    "cylinder",
    "mesh",
    "plane",
)

# static subsets of a GJK simplex's four vertices, smallest first
_SUBSETS = tuple(s for k in range(1, 5) for s in combinations(range(4), k))


class Shape(NamedTuple):
    """A geom's shape as GJK sees it (static, from the model).

    ``kind``: the core, ``"point"`` (a sphere), ``"segment"`` (a capsule:
    ``half = (0, 0, h)``), ``"box"`` (half-extents ``half``), ``"ellipsoid"``,
    ``"cylinder"`` (``half = (r, r, h)``), ``"mesh"`` (``vertices (V, 3)`` in
    the geom frame) or ``"plane"``. ``radius``: the sphere swept over the core."""

    kind: str
    half: np.ndarray  # (3,)
    radius: float
    vertices: np.ndarray | None = None  # (V, 3), kind "mesh"
    mesh: int = -1  # mesh id (groups pairs whose vertices are the same)


def geom_shape(model: mujoco.MjModel, geom: int) -> Shape:
    """The :class:`Shape` of geom ``geom``; a height field or SDF raises ``ModelError``."""
    t, size = int(model.geom_type[geom]), np.asarray(model.geom_size[geom], np.float64)
    G = mujoco.mjtGeom
    if t == G.mjGEOM_SPHERE:
        return Shape(POINT, np.zeros(3), float(size[0]))
    if t == G.mjGEOM_CAPSULE:
        return Shape(SEGMENT, np.array([0.0, 0.0, size[1]]), float(size[0]))
    if t == G.mjGEOM_BOX:
        return Shape(BOX, size.copy(), 0.0)
    if t == G.mjGEOM_ELLIPSOID:
        return Shape(ELLIPSOID, size.copy(), 0.0)
    if t == G.mjGEOM_CYLINDER:
        return Shape(CYLINDER, np.array([size[0], size[0], size[1]]), 0.0)
    if t == G.mjGEOM_PLANE:
        return Shape(PLANE, np.zeros(3), 0.0)
    if t == G.mjGEOM_MESH:
        mid = int(model.geom_dataid[geom])
        adr, num = int(model.mesh_vertadr[mid]), int(model.mesh_vertnum[mid])
        return Shape(MESH, np.zeros(3), 0.0, np.asarray(model.mesh_vert[adr : adr + num], np.float64), mid)
    name = mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_GEOM, geom) or f"#{geom}"
    raise ModelError(
        f"geom {name!r} is a {mujoco.mjtGeom(t).name.removeprefix('mjGEOM_').lower()}: distances are "
        "computed for spheres, capsules, boxes, ellipsoids, cylinders, convex meshes and planes"
    )


class Core(NamedTuple):
    """A geom's traced pose and size: ``pos (3,)``, ``rot (3, 3)`` (world),
    ``half (3,)`` and ``radius ()`` as in :class:`Shape`."""

    pos: jax.Array
    rot: jax.Array
    half: jax.Array
    radius: jax.Array


class Distance(NamedTuple):
    """See the module docstring; each field per pair (leading axes under vmap)."""

    distance: jax.Array  # ()
    point_a: jax.Array  # (3,) on a's surface
    point_b: jax.Array  # (3,) on b's surface
    normal: jax.Array  # (3,) unit, from a to b


def _sign(x):
    return jnp.where(x >= 0, 1.0, -1.0).astype(x.dtype)


def support(kind: str, core: Core, direction: jax.Array, vertices: np.ndarray | None = None) -> jax.Array:
    """``(3,)`` world point of ``core`` farthest along ``direction`` (world)."""
    u = core.rot.T @ direction
    h = core.half
    tiny = jnp.finfo(u.dtype).tiny
    if kind in (POINT, SEGMENT, BOX):  # a box with zero extents where the core has none
        s = h * _sign(u)
    elif kind == ELLIPSOID:
        hu = h * u
        n = jnp.sqrt(jnp.maximum(hu @ hu, tiny))
        s = h * hu / n
    elif kind == CYLINDER:
        r = jnp.sqrt(u[0] ** 2 + u[1] ** 2)
        radial = jnp.where(r > 0, 1.0 / jnp.maximum(r, tiny), 0.0) * h[0]
        s = jnp.stack([u[0] * radial, u[1] * radial, h[2] * _sign(u[2])])
    elif kind == MESH:
        V = jnp.asarray(vertices, u.dtype)
        s = V[jnp.argmax(V @ u)]
    else:
        raise ConfigurationError(f"no support function for {kind!r}")
    return core.pos + core.rot @ s


def _solve_gram(G: jax.Array, r: jax.Array) -> tuple[jax.Array, jax.Array]:
    """``(G⁻¹ r, det G)`` for a symmetric ``G`` of size 1–3 (closed form: no
    LAPACK call inside a batched loop); ``G⁻¹ r`` is garbage where ``det ≈ 0``."""
    k = G.shape[0]
    if k == 1:
        det = G[0, 0]
        adj = jnp.ones((1, 1), G.dtype)
    elif k == 2:
        det = G[0, 0] * G[1, 1] - G[0, 1] * G[1, 0]
        adj = jnp.array([[G[1, 1], -G[0, 1]], [-G[1, 0], G[0, 0]]])
    else:
        c0, c1, c2 = jnp.cross(G[1], G[2]), jnp.cross(G[2], G[0]), jnp.cross(G[0], G[1])
        det = G[0] @ c0
        adj = jnp.stack([c0, c1, c2])
    safe = jnp.where(det != 0, det, 1.0)
    return adj @ r / safe, det


def _closest_on_simplex(P: jax.Array, mask: jax.Array) -> tuple[jax.Array, jax.Array]:
    """The point of ``conv{P_i : mask_i}`` nearest the origin, as barycentric
    weights ``λ (4,)`` and the vertices it needs (``mask (4,)``): the nearest of
    every face's affine projection that lies in the face (each such projection
    is a point of the hull, and the nearest point projects onto its own face).
    The faces of one size are computed together (one vmapped block per size)."""
    eps = jnp.finfo(P.dtype).eps
    lams, oks, norms = [], [], []
    for k in range(1, 5):
        idx = np.asarray([s for s in _SUBSETS if len(s) == k])  # (S, k)
        Q = P[idx]  # (S, k, 3)
        if k == 1:
            lam = jnp.ones((len(idx), 1), P.dtype)
            ok = jnp.ones(len(idx), bool)
        else:
            D = Q[:, 1:] - Q[:, :1]  # (S, k − 1, 3)
            G = jnp.einsum("sij,skj->sik", D, D)
            mu, det = jax.vmap(_solve_gram)(G, -jnp.einsum("sij,sj->si", D, Q[:, 0]))
            lam = jnp.concatenate([1.0 - jnp.sum(mu, axis=1, keepdims=True), mu], axis=1)
            scale = jnp.trace(G, axis1=1, axis2=2) ** (k - 1)
            ok = (det > eps * scale) & jnp.all(lam >= 0, axis=1)
        ok = ok & jnp.all(mask[idx], axis=1)
        x = jnp.einsum("sk,skj->sj", lam, Q)
        lams.append(jnp.zeros((len(idx), 4), P.dtype).at[np.arange(len(idx))[:, None], idx].set(lam))
        oks.append(ok)
        norms.append(jnp.sum(x * x, axis=1))
    oks, norms = jnp.concatenate(oks), jnp.concatenate(norms)
    best = jnp.argmin(jnp.where(oks, norms, jnp.inf))
    lam = jnp.concatenate(lams)[best]
    used = jnp.asarray(np.array([[i in s for i in range(4)] for s in _SUBSETS]))[best]
    return lam, used


def _point_segment(p: jax.Array, seg: Core) -> jax.Array:
    """The point of segment ``seg`` nearest ``p``."""
    u, h = seg.rot[:, 2], seg.half[2]
    t = jnp.clip((p - seg.pos) @ u, -h, h)
    return seg.pos + t * u


def _segment_segment(a: Core, b: Core) -> tuple[jax.Array, jax.Array]:
    """The nearest points of two segments (parallel ones: the pair nearest the
    middle of their overlap's projection, as any pair of the overlap is)."""
    ua, ub, ha, hb = a.rot[:, 2], b.rot[:, 2], a.half[2], b.half[2]
    r = a.pos - b.pos
    c = ua @ ub
    denom = 1.0 - c * c  # |ua × ub|², both unit
    parallel = denom <= 16 * jnp.finfo(r.dtype).eps
    # unconstrained nearest parameters, then each clamped and the other re-solved
    s = jnp.where(parallel, 0.0, (c * (ub @ r) - ua @ r) / jnp.where(parallel, 1.0, denom))
    s = jnp.clip(s, -ha, ha)
    t = jnp.clip((ub @ r) + c * s, -hb, hb)
    s = jnp.clip(c * t - ua @ r, -ha, ha)
    # parallel: the middle of the overlap of b's projection onto a's line
    lo = jnp.maximum(-ha, jnp.minimum(-(ua @ r) - hb * jnp.abs(c), -(ua @ r) + hb * jnp.abs(c)))
    hi = jnp.minimum(ha, jnp.maximum(-(ua @ r) - hb * jnp.abs(c), -(ua @ r) + hb * jnp.abs(c)))
    s_par = jnp.clip(0.5 * (lo + hi), -ha, ha)
    s = jnp.where(parallel, s_par, s)
    t = jnp.where(parallel, jnp.clip((ub @ r) + c * s, -hb, hb), t)
    return a.pos + s * ua, b.pos + t * ub


def _point_box(p: jax.Array, box: Core) -> jax.Array:
    """The point of the solid box ``box`` nearest ``p`` (``p`` itself inside)."""
    local = box.rot.T @ (p - box.pos)
    return box.pos + box.rot @ jnp.clip(local, -box.half, box.half)


def _closed_form(kind_a, a: Core, kind_b, b: Core):
    """Core witness points ``(p_a, p_b)`` where a closed form exists, else None."""
    if kind_a == POINT and kind_b == POINT:
        return a.pos, b.pos
    if kind_a == POINT and kind_b == SEGMENT:
        return a.pos, _point_segment(a.pos, b)
    if kind_a == SEGMENT and kind_b == POINT:
        return _point_segment(b.pos, a), b.pos
    if kind_a == SEGMENT and kind_b == SEGMENT:
        return _segment_segment(a, b)
    if kind_a == POINT and kind_b == BOX:
        return a.pos, _point_box(a.pos, b)
    if kind_a == BOX and kind_b == POINT:
        return _point_box(b.pos, a), b.pos
    return None


def _gjk(kind_a, a: Core, kind_b, b: Core, vertices_a, vertices_b, max_iterations: int):
    """Core witness points ``(p_a, p_b)`` of ``min |p_a − p_b|`` over the cores,
    and whether the cores overlap."""
    dtype = a.pos.dtype
    eps = jnp.finfo(dtype).eps
    s_a = lambda u: support(kind_a, a, u, vertices_a)
    s_b = lambda u: support(kind_b, b, u, vertices_b)
    c = b.pos - a.pos
    c = jnp.where(c @ c > 0, c, jnp.array([1.0, 0.0, 0.0], dtype))
    A = jnp.zeros((4, 3), dtype).at[0].set(s_a(c))
    B = jnp.zeros((4, 3), dtype).at[0].set(s_b(-c))
    mask = jnp.array([True, False, False, False])
    lam = jnp.array([1.0, 0.0, 0.0, 0.0], dtype)
    scale = jnp.sqrt(c @ c) + jnp.sum(jnp.abs(a.half)) + jnp.sum(jnp.abs(b.half))
    tiny = (100 * eps * scale) ** 2

    def body(carry):
        A, B, mask, lam, it, _ = carry
        v = lam @ (A - B)
        vv = v @ v
        pa, pb = s_a(-v), s_b(v)
        converged = (vv - v @ (pa - pb) <= 4 * eps * vv) | (vv <= tiny)
        slot = jnp.argmin(mask)
        A2, B2, m2 = A.at[slot].set(pa), B.at[slot].set(pb), mask.at[slot].set(True)
        lam2, m3 = _closest_on_simplex(A2 - B2, m2)
        v2 = lam2 @ (A2 - B2)
        take = ~converged & (v2 @ v2 < vv)
        A, B = jnp.where(take, A2, A), jnp.where(take, B2, B)
        mask, lam = jnp.where(take, m3, mask), jnp.where(take, lam2, lam)
        done = ~take | (v2 @ v2 <= tiny) | jnp.all(m3)
        return A, B, mask, lam, it + 1, done

    carry = (A, B, mask, lam, 0, False)
    A, B, mask, lam, _, _ = jax.lax.while_loop(lambda c: ~c[5] & (c[4] < max_iterations), body, carry)
    pa, pb = lam @ A, lam @ B
    v = pb - pa
    return pa, pb, (v @ v <= tiny) | jnp.all(mask)


def signed_distance(
    kind_a: str,
    a: Core,
    kind_b: str,
    b: Core,
    vertices_a: np.ndarray | None = None,
    vertices_b: np.ndarray | None = None,
    max_iterations: int = 32,
) -> Distance:
    """The :class:`Distance` from geom ``a`` to geom ``b`` (kinds static, see
    :class:`Shape`; a plane only as ``a``). Differentiable in the poses as the
    module docstring says; finite for every finite input."""
    sg = jax.lax.stop_gradient
    a0, b0 = jax.tree.map(sg, a), jax.tree.map(sg, b)
    if kind_b == PLANE:
        raise ConfigurationError("a plane must be geom a")
    if kind_a == PLANE:
        n = a0.rot[:, 2]
        pb = support(kind_b, b0, -n, vertices_b)
        pa = pb - (n @ (pb - a0.pos)) * n
        overlap = jnp.asarray(False)
    else:
        closed = _closed_form(kind_a, a0, kind_b, b0)
        if closed is None:
            pa, pb, overlap = _gjk(kind_a, a0, kind_b, b0, vertices_a, vertices_b, max_iterations)
        else:
            pa, pb = closed
            scale = jnp.sum(jnp.abs(a0.half)) + jnp.sum(jnp.abs(b0.half)) + jnp.sqrt(jnp.sum((b0.pos - a0.pos) ** 2))
            overlap = jnp.sum((pb - pa) ** 2) <= (100 * jnp.finfo(pa.dtype).eps * scale) ** 2
        v = pb - pa
        centres = b0.pos - a0.pos
        fallback = jnp.where(centres @ centres > 0, centres, jnp.array([0.0, 0.0, 1.0], v.dtype))
        w = jnp.where(overlap, fallback, v)
        n = w / jnp.sqrt(w @ w)
        mid = 0.5 * (pa + pb)
        pa, pb = jnp.where(overlap, mid, pa), jnp.where(overlap, mid, pb)
    n = sg(n)
    # the witness points, fixed on their geoms, moved with the (differentiable) poses
    local_a, local_b = sg(a0.rot.T @ (pa - a0.pos)), sg(b0.rot.T @ (pb - b0.pos))
    pa, pb = a.pos + a.rot @ local_a, b.pos + b.rot @ local_b
    d = n @ (pb - pa) - a.radius - b.radius
    return Distance(d, pa + a.radius * n, pb - b.radius * n, n)


def geom_name(model: mujoco.MjModel, g: int) -> str:
    """The geom's name, or ``"<body> geom <k>"`` for the k-th geom of its body."""
    name = mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_GEOM, g)
    if name:
        return name
    b = int(model.geom_bodyid[g])
    body = "world" if b == 0 else (mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_BODY, b) or f"body {b}")
    return f"{body} geom {g - int(model.body_geomadr[b])}"


def plane_first(model: mujoco.MjModel, pairs, shapes: dict | None = None) -> list[tuple[int, int]]:
    """The geom id ``pairs`` with a plane, where there is one, as geom a (what
    :func:`signed_distance` takes); ``shapes``: their :class:`Shape` by geom id,
    if already made. Raises ``ModelError`` for a pair of two planes."""
    shapes = shapes or {g: geom_shape(model, g) for pair in pairs for g in pair}
    ordered = []
    for a, b in pairs:
        if shapes[a].kind == PLANE and shapes[b].kind == PLANE:
            raise ModelError(f"geoms {geom_name(model, a)!r} and {geom_name(model, b)!r} are both planes")
        ordered.append((b, a) if shapes[b].kind == PLANE else (a, b))
    return ordered


def least_distance(model: mujoco.MjModel, pairs) -> "callable":
    """``f(geom_xpos (ngeom, 3), geom_xmat (ngeom, 9)) -> ()``: the least signed
    distance over the geom id ``pairs`` (static) at the geoms' world poses, as
    an ``mjx.Data`` carries them after its kinematics."""
    shapes = {g: geom_shape(model, g) for pair in pairs for g in pair}
    ordered = plane_first(model, pairs, shapes)

    def f(geom_xpos: jax.Array, geom_xmat: jax.Array) -> jax.Array:
        core = lambda g: Core(
            geom_xpos[g],
            geom_xmat[g].reshape(3, 3),
            jnp.asarray(shapes[g].half, geom_xpos.dtype),
            jnp.asarray(shapes[g].radius, geom_xpos.dtype),
        )
        d = [
            signed_distance(
                shapes[a].kind, core(a), shapes[b].kind, core(b), shapes[a].vertices, shapes[b].vertices
            ).distance
            for a, b in ordered
        ]
        return jnp.min(jnp.stack(d))

    return f
