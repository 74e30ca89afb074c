"""Collision avoidance: a velocity damper per geom pair that keeps the pair's
signed distance above a minimum.

For a pair ``(a, b)`` at signed distance ``d`` (:mod:`qpjax.distance`), with
witness points ``p_a``, ``p_b`` and unit normal ``n`` from ``a`` to ``b``, the
distance changes at ``ḋ = nᵀ (J_b(p_b) − J_a(p_a)) v``, where ``J_x(p)`` is the
``(3, nc)`` Jacobian of the point ``p`` fixed on geom ``x``'s body. The row

    nᵀ (J_a(p_a) − J_b(p_b)) v ≤ ξ (d − d_min) / dt

lets the gap to ``d_min`` close by at most the fraction ``ξ`` per control
period (a first-order velocity damper; Faverjon & Tournassoud 1987, as mink's
``CollisionAvoidanceLimit`` and OpenSoT write it). A pair farther than the
detection distance gives ``h = +inf``: its row is dropped, with no change of
shape; so does a pair whose distance the controlled joints do not change to
first order (``max |nᵀ(J_a − J_b)| ≤ 1e-6``, e.g. a witness point on the
joints' axes), whose row would limit nothing. Choose the detection distance above the most a pair can close in one
period. On a controller with joint forces the row acts on the next velocity
``v = q̇ + dt M⁻¹ τ``, which the dynamics equality ties to ``τ``: it is then
the acceleration form ``nᵀ(J_a − J_b)(q̇ + dt q̈) ≤ ξ (d − d_min)/dt``.
"""

from collections.abc import Sequence
from typing import NamedTuple

import jax
import jax.numpy as jnp
import mujoco
import numpy as np

from qpjax import distance, kinematics
from qpjax.constraints.base import Constraint, ConstraintRows
from qpjax.context import BuildContext, State
from qpjax.errors import ConfigurationError, ModelError
from qpjax.params import params_type
from qpjax.variables import JOINT_VELOCITY

GeomSet = str | Sequence[str]

# |∂ḋ/∂v| below which a pair's distance counts as unmoved by the joints (m per unit joint velocity)
STILL = 1e-6


@params_type
class CollisionAvoidanceParams(NamedTuple):
    minimum_distance: jax.Array  # () or (p,) d_min, m
    detection_distance: jax.Array  # () or (p,) pairs farther than this give no row, m
    gain: jax.Array  # () or (p,) ξ in (0, 1]: the fraction of the gap to d_min closed per period at most
    active: jax.Array = 1.0  # 1: on; 0: the element contributes no rows (traced: switch it any tick)


class _Group(NamedTuple):
    """Pairs of one shape kind each side (static), computed as one vmapped GJK."""

    kind_a: str
    kind_b: str
    vertices_a: np.ndarray | None
    vertices_b: np.ndarray | None
    frame_a: np.ndarray  # (P,) frame index of geom a's body
    frame_b: np.ndarray
    pos_a: np.ndarray  # (P, 3) geom a in its body's frame
    rot_a: np.ndarray  # (P, 3, 3)
    pos_b: np.ndarray
    rot_b: np.ndarray
    half_a: np.ndarray  # (P, 3)
    half_b: np.ndarray
    radius_a: np.ndarray  # (P,)
    radius_b: np.ndarray


def _geoms(m: mujoco.MjModel, names: GeomSet, groups) -> list[int]:
    """Geom ids of a geom name, a body name (its geoms, in ``groups`` if given) or a list of those."""
    out = []
    for name in [names] if isinstance(names, str) else list(names):
        g = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, name)
        if g >= 0:
            out.append(g)
            continue
        b = 0 if name == "world" else mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, name)
        if b < 0:
            geoms = [n for n in (mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_GEOM, i) for i in range(m.ngeom)) if n]
            bodies = [n for n in (mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_BODY, i) for i in range(m.nbody)) if n]
            raise ModelError(
                f"{name!r} is neither a geom nor a body; geoms: {', '.join(geoms) or '(none named)'}; "
                f"bodies: {', '.join(bodies)}"
            )
        out += [
            g for g in range(m.ngeom) if m.geom_bodyid[g] == b and (groups is None or int(m.geom_group[g]) in groups)
        ]
    return out


def _is_capsule(m: mujoco.MjModel, g: int) -> bool:
    return int(m.geom_type[g]) == int(mujoco.mjtGeom.mjGEOM_CAPSULE)


def _excluded(m: mujoco.MjModel, g1: int, g2: int) -> bool:
    """Whether MuJoCo's own body filter drops the pair: one rigid body (same weld),
    parent and child (unless one is welded to the world, or ``filterparent`` is
    off), or an ``<exclude>``."""
    b1, b2 = int(m.geom_bodyid[g1]), int(m.geom_bodyid[g2])
    w1, w2 = int(m.body_weldid[b1]), int(m.body_weldid[b2])
    if w1 == w2:
        return True
    filterparent = not (m.opt.disableflags & int(mujoco.mjtDisableBit.mjDSBL_FILTERPARENT))
    parent = lambda w: int(m.body_weldid[int(m.body_parentid[w])])
    if filterparent and w1 != 0 and w2 != 0 and (w1 == parent(w2) or w2 == parent(w1)):
        return True
    signatures = set(np.asarray(m.exclude_signature).tolist())
    return ((min(b1, b2) << 16) + max(b1, b2)) in signatures


def geom_pair_ids(
    m: mujoco.MjModel, pairs: Sequence[tuple[GeomSet, GeomSet]], groups: Sequence[int] | None = None
) -> list[tuple[int, int]]:
    """The geom id pairs that ``pairs`` (sides as in :class:`CollisionAvoidanceConstraint`)
    name, each once, without those MuJoCo's body filter drops."""
    chosen, seen = [], set()
    for side_a, side_b in pairs:
        for g1 in _geoms(m, side_a, groups):
            for g2 in _geoms(m, side_b, groups):
                key = (min(g1, g2), max(g1, g2))
                if g1 != g2 and key not in seen and not _excluded(m, g1, g2):
                    seen.add(key)
                    chosen.append((g1, g2))
    return chosen


class CollisionAvoidanceConstraint(Constraint):
    """Keep geom pairs apart: one velocity-damper row per pair (module docstring).

    Args:
        pairs: ``[(side_a, side_b), ...]``; a side is a geom name, a body name
            (its geoms) or a list of those. Every geom of ``side_a`` is paired
            with every geom of ``side_b``, except pairs MuJoCo's body filter
            drops (one rigid body, parent and child, ``<exclude>``). The
            geoms' ``contype``/``conaffinity`` are not consulted: name the
            geoms to keep apart.
        minimum_distance, detection_distance, gain: the default params
            (:class:`CollisionAvoidanceParams`; traced).
        groups: where a side names a body, only its geoms in these geom
            groups (None: all), e.g. ``(3,)`` for collision geoms beside
            visual meshes.
        capsule_samples: spheres along each capsule with rows of their own (static; 0: none).
        max_iterations: of GJK per pair (static).

    Rows: per pair, one for its closest points, and where a side is a
    capsule, one for each of ``capsule_samples`` spheres of its radius spaced
    along its segment (ends included) against the other geom: where the
    capsule turns parallel to the other surface its closest point jumps along
    it, and the part it leaves would approach unlimited. After
    ``add_constraint`` (on the controller's copy,
    ``controller.spec.constraints[name]``), per row in order: :attr:`geom_pairs`
    (names), :attr:`geom_ids` and :attr:`row_parts` (``(f_a, f_b)``: None the
    whole geom, ``f`` the sphere at ``f`` half-lengths along the capsule's z).
    """

    variables = (JOINT_VELOCITY,)

    def __init__(
        self,
        pairs: Sequence[tuple[GeomSet, GeomSet]],
        minimum_distance: float = 0.01,
        detection_distance: float = 0.1,
        gain: float = 0.5,
        groups: Sequence[int] | None = None,
        capsule_samples: int = 5,
        max_iterations: int = 32,
    ) -> None:
        if isinstance(pairs, tuple) and len(pairs) == 2 and all(isinstance(p, str) for p in pairs):
            pairs = [pairs]
        self.pairs = [tuple(p) for p in pairs]
        if not self.pairs or any(len(p) != 2 for p in self.pairs):
            raise ConfigurationError(f"pairs must be a list of (side_a, side_b), got {pairs!r}")
        if not 0 <= minimum_distance < detection_distance:
            raise ConfigurationError(
                f"need 0 ≤ minimum_distance < detection_distance, got {minimum_distance} and {detection_distance}"
            )
        if not 0 < gain <= 1:
            raise ConfigurationError(f"gain must be in (0, 1], got {gain}")
        self.minimum_distance, self.detection_distance, self.gain = minimum_distance, detection_distance, gain
        self.groups = None if groups is None else tuple(groups)
        self.max_iterations = int(max_iterations)
        if capsule_samples < 0 or capsule_samples == 1:
            raise ConfigurationError(f"capsule_samples must be 0 or at least 2 (the ends), got {capsule_samples}")
        self.capsule_samples = int(capsule_samples)

    def bind(self, ctx: BuildContext) -> None:
        m = ctx.model
        chosen = geom_pair_ids(m, self.pairs, self.groups)
        if not chosen:
            raise ConfigurationError(
                f"pairs {self.pairs} give no geom pair: each side names no geom, or MuJoCo's body filter "
                "drops every pair (one rigid body, parent and child, <exclude>)"
            )
        shapes = {g: distance.geom_shape(m, g) for pair in chosen for g in pair}
        ordered = distance.plane_first(m, chosen, shapes)
        # rows: each pair's closest points, and spheres along a capsule against the other
        # geom (where the capsule turns parallel to the other surface, its closest point
        # jumps along it; the spheres' closest points move continuously)
        along = np.linspace(-1.0, 1.0, self.capsule_samples) if self.capsule_samples > 1 else ()
        parts = lambda g: (None, *along) if _is_capsule(m, g) else (None,)
        rows = []
        for g1, g2 in ordered:
            rows += [(g1, g2, f, None) for f in parts(g1)]
            rows += [(g1, g2, None, f) for f in parts(g2)[1:]]

        def part(g, f):
            """(shape, position and rotation in the body) of geom ``g`` (``f`` None), or
            of the sphere at ``f`` half-lengths along its z (a capsule's)."""
            shape, R = shapes[g], kinematics.quaternion_matrix(m.geom_quat[g])
            pos = np.asarray(m.geom_pos[g], np.float64)
            if f is not None:
                pos = pos + R @ np.array([0.0, 0.0, f * shape.half[2]])
                shape = shape._replace(kind=distance.POINT, half=np.zeros(3))
            return shape, pos, R

        keys = {}
        for g1, g2, e1, e2 in rows:
            s1, s2 = part(g1, e1)[0], part(g2, e2)[0]
            keys.setdefault((s1.kind, s2.kind, s1.mesh, s2.mesh), []).append((g1, g2, e1, e2))
        self._groups, self.geom_pairs, self.geom_ids, self.row_parts = [], [], [], []
        for (kind_a, kind_b, _, _), members in keys.items():
            pa = [part(g1, e1) for g1, _, e1, _ in members]
            pb = [part(g2, e2) for _, g2, _, e2 in members]
            frames = lambda gs: np.asarray([ctx.body_frame_index(int(m.geom_bodyid[g])) for g in gs])
            self._groups.append(
                _Group(
                    kind_a,
                    kind_b,
                    pa[0][0].vertices,
                    pb[0][0].vertices,
                    frames([r[0] for r in members]),
                    frames([r[1] for r in members]),
                    np.stack([x[1] for x in pa]),
                    np.stack([x[2] for x in pa]),
                    np.stack([x[1] for x in pb]),
                    np.stack([x[2] for x in pb]),
                    np.stack([x[0].half for x in pa]),
                    np.stack([x[0].half for x in pb]),
                    np.asarray([x[0].radius for x in pa]),
                    np.asarray([x[0].radius for x in pb]),
                )
            )
            self.geom_ids += [(int(g1), int(g2)) for g1, g2, _, _ in members]
            self.row_parts += [(e1, e2) for _, _, e1, e2 in members]
            name = lambda g: distance.geom_name(m, int(g))
            self.geom_pairs += [(name(g1), name(g2)) for g1, g2, _, _ in members]

    def default_params(self, ctx: BuildContext) -> CollisionAvoidanceParams:
        return CollisionAvoidanceParams(
            np.float64(self.minimum_distance), np.float64(self.detection_distance), np.float64(self.gain)
        )

    def distances(self, state: State) -> distance.Distance:
        """The :class:`qpjax.distance.Distance` of every pair at ``state``, in the
        order of :attr:`geom_pairs` (the rows' order), each field ``(p, …)``."""
        return self._evaluate(state)[0]

    def _evaluate(self, state: State) -> tuple[distance.Distance, jax.Array]:
        k = state.kin
        dtype = k.pos.dtype
        c = lambda a: jnp.asarray(a, dtype)
        out, jac = [], []
        for g in self._groups:

            def core(frame, pos, rot, half, radius):
                x, R = k.pos[frame], k.rot[frame]
                return distance.Core(x + jnp.einsum("pij,pj->pi", R, c(pos)), R @ c(rot), c(half), c(radius)), (
                    x,
                    k.jac[frame],
                )

            core_a, (xa, Ja) = core(g.frame_a, g.pos_a, g.rot_a, g.half_a, g.radius_a)
            core_b, (xb, Jb) = core(g.frame_b, g.pos_b, g.rot_b, g.half_b, g.radius_b)

            def pair(a, b, g=g):
                return distance.signed_distance(
                    g.kind_a, a, g.kind_b, b, g.vertices_a, g.vertices_b, self.max_iterations
                )

            dist = jax.vmap(pair)(core_a, core_b)
            # (p, 3, nc) Jacobians of the witness points: J_v + J_ω × (p − x)
            point = lambda J, p, x: J[:, :3] + jnp.cross(J[:, 3:], (p - x)[:, :, None], axis=1)
            Jpa, Jpb = point(Ja, dist.point_a, xa), point(Jb, dist.point_b, xb)
            out.append(dist)
            jac.append(jnp.einsum("pi,pij->pj", dist.normal, Jpa - Jpb))
        return jax.tree.map(lambda *xs: jnp.concatenate(xs), *out), jnp.concatenate(jac)

    def rows(self, params: CollisionAvoidanceParams, state: State) -> ConstraintRows:
        dist, G = self._evaluate(state)
        d = dist.distance
        h = params.gain * (d - params.minimum_distance) / state.dt
        # a pair whose distance the controlled joints do not change (to first order:
        # a witness point on the joints' axes) gives no row: there is nothing to limit
        moves = jnp.max(jnp.abs(G), axis=1) > STILL
        G = jnp.where(moves[:, None], G, 0.0)
        return ConstraintRows({JOINT_VELOCITY: G}, jnp.where((d <= params.detection_distance) & moves, h, jnp.inf))
