"""Kinematics and dynamics of a kinematic tree from MJX: the only module that calls MJX.

Every output is in the dtype of ``data.qpos``.

From an ``mjx.Data`` with ``qpos``/``qvel`` set, :func:`compute` runs MJX's
position and velocity stages (kinematics, COM, composite inertia, RNE) and
returns, for a static list of frames (bodies or sites) and a static group of
controlled joints, everything the tasks and constraints need:

* frame poses ``pos (F, 3)``, ``rot (F, 3, 3)`` in the world;
* frame Jacobians ``jac (F, 6, nc)``: the world-frame twist ``[v; ω]`` of the
  frame's origin, per controlled joint velocity (:func:`frame_jacobian`: C's
  ``mj_jac`` restricted to the controlled joints);
* ``M (nc, nc)``: the controlled-joint block of the joint-space inertia matrix
  (armature included), ``bias (nc,)``: ``qfrc_bias`` (gravity, Coriolis,
  centrifugal) of the controlled joints;
* ``q (nc,)``, ``qdot (nc,)`` of the controlled joints.

A tree of hinge and slide joints (arms as they come) takes
:func:`chain_kinematics` instead: the same poses and Jacobians along the
frames' chains, and the same ``M`` and ``bias`` by composite-rigid-body
inertias and a recursive Newton–Euler pass over the bodies the controlled
joints move, in a small fraction of the operations (``docs/performance.md``).
Trees with free or ball joints on those bodies take MJX's stages.
"""

import copy
import warnings
from typing import NamedTuple

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
from mujoco import mjx

from qpjax.errors import ConfigurationError, ModelError
from qpjax.rotation import skew


class Frame(NamedTuple):
    """A frame on the robot: a MuJoCo body or site, by id (static)."""

    kind: str  # "body" | "site" | "world"
    id: int
    body: int  # the body the frame moves with


class Kinematics(NamedTuple):
    pos: jax.Array
    rot: jax.Array
    jac: jax.Array
    M: jax.Array
    bias: jax.Array
    q: jax.Array
    qdot: jax.Array


def frame(model: mujoco.MjModel, name: str) -> Frame:
    """Resolve a body or site name (bodies first); ``"world"`` is the world frame."""
    if name == "world":
        return Frame("world", 0, 0)
    bid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, name)
    if bid >= 0:
        return Frame("body", bid, bid)
    sid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SITE, name)
    if sid >= 0:
        return Frame("site", sid, int(model.site_bodyid[sid]))
    bodies = [mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_BODY, i) for i in range(model.nbody)]
    sites = [mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_SITE, i) for i in range(model.nsite)]
    raise ModelError(
        f"unknown body or site {name!r}; bodies: {', '.join(b for b in bodies if b)}; "
        f"sites: {', '.join(s for s in sites if s) or '(none)'}"
    )


def joint_dofs(model: mujoco.MjModel, joints) -> tuple[list[int], list[int]]:
    """(dof indices, qpos indices) of named hinge/slide joints (None: all of them)."""
    hinge_slide = (int(mujoco.mjtJoint.mjJNT_HINGE), int(mujoco.mjtJoint.mjJNT_SLIDE))
    valid = [
        mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_JOINT, j)
        for j in range(model.njnt)
        if model.jnt_type[j] in hinge_slide
    ]
    if joints is None:
        ids = [j for j in range(model.njnt) if model.jnt_type[j] in hinge_slide]
    else:
        ids = []
        for name in joints:
            j = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, name)
            if j < 0 or model.jnt_type[j] not in hinge_slide:
                raise ModelError(f"unknown hinge/slide joint {name!r}; valid joints: {', '.join(valid)}")
            ids.append(j)
        if len(set(ids)) != len(ids):
            raise ModelError(f"duplicate joints in {list(joints)}")
    if not ids:
        raise ModelError("the model has no hinge or slide joint to control")
    return [int(model.jnt_dofadr[j]) for j in ids], [int(model.jnt_qposadr[j]) for j in ids]


class Thrusters(NamedTuple):
    """A vehicle's thrusters in a model (:func:`vehicle_thrusters`)."""

    body: int  # the vehicle body
    dof: int  # first dof of its free joint
    names: tuple[str, ...]  # actuator names, in the order of the thrust commands
    actuators: tuple[int, ...]
    sites: tuple[int, ...]  # each thruster's site (its z-axis the thrust direction with a unit gear)
    gears: np.ndarray  # (nt, 6) actuator gears


def _site_actuators(model: mujoco.MjModel) -> list[int]:
    return [a for a in range(model.nu) if model.actuator_trntype[a] == int(mujoco.mjtTrn.mjTRN_SITE)]


def vehicle_thrusters(model: mujoco.MjModel, vehicle: str, thrusters=None) -> Thrusters:
    """The vehicle body (it must have a free joint) and its thrusters: site
    actuators by name (None: every site actuator of the model)."""
    body = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, vehicle)
    if body < 0:
        names = [mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_BODY, i) for i in range(1, model.nbody)]
        raise ModelError(f"unknown vehicle body {vehicle!r}; bodies: {', '.join(names)}")
    jnt = int(model.body_jntadr[body])
    if model.body_jntnum[body] < 1 or model.jnt_type[jnt] != int(mujoco.mjtJoint.mjJNT_FREE):
        raise ModelError(f"vehicle body {vehicle!r} must have a free joint (a floating base)")
    site_acts = _site_actuators(model)
    if thrusters is None:
        acts = site_acts
        if not acts:
            raise ModelError("the model has no site actuator to use as a thruster")
    else:
        acts = []
        for name in thrusters:
            a = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_ACTUATOR, name)
            if a < 0:
                valid = [mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_ACTUATOR, i) for i in site_acts]
                raise ModelError(f"unknown thruster {name!r}; site actuators: {', '.join(valid)}")
            if a not in site_acts:
                raise ModelError(
                    f"thruster {name!r} is not a site actuator (a thruster is an actuator "
                    "on a site whose z-axis is the thrust direction)"
                )
            acts.append(a)
        if len(set(acts)) != len(acts):
            raise ConfigurationError(f"duplicate thrusters in {list(thrusters)}")
    names = tuple(mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_ACTUATOR, a) for a in acts)
    gears = np.asarray(model.actuator_gear[acts], np.float64)
    for n, g in zip(names, gears):
        if np.linalg.norm(g[:3]) == 0:
            raise ModelError(
                f"thruster {n!r} has a zero thrust axis (gear {g.tolist()}); "
                "use gear='0 0 1 0 0 0' to thrust along the site's z-axis"
            )
    sites = tuple(int(model.actuator_trnid[a, 0]) for a in acts)
    return Thrusters(body, int(model.jnt_dofadr[jnt]), names, tuple(acts), sites, gears)


def controller_model(model: mujoco.MjModel) -> mujoco.MjModel:
    """A copy of ``model`` with what a controller does not need made MJX-compatible.

    A controller reads kinematics, the inertia matrix and bias forces (MJX's
    position and velocity stages) and nothing of the physics step: the copy
    has Euler integration (MJX rejects ``integrator="implicit"``), contacts
    and other constraints disabled, no geom collides (mesh geoms then need no
    collision support), and no noslip iterations. Bodies, joints, inertias,
    sites and actuators are unchanged, so an ``mjx.Data`` of the original
    model (a simulation with contacts) is a valid input."""
    m = copy.deepcopy(model)
    m.opt.integrator = mujoco.mjtIntegrator.mjINT_EULER
    m.opt.disableflags |= int(mujoco.mjtDisableBit.mjDSBL_CONTACT) | int(mujoco.mjtDisableBit.mjDSBL_CONSTRAINT)
    m.opt.noslip_iterations = 0
    m.geom_contype[:] = 0
    m.geom_conaffinity[:] = 0
    return m


def device() -> jax.Device:
    """The device MJX models and data go on: this process's first device.

    MJX's own default is ``jax.devices()[0]``, which under ``jax.distributed``
    belongs to process 0 only; every other process then holds arrays it cannot
    address."""
    return jax.local_devices()[0]


def put_model(model: mujoco.MjModel) -> mjx.Model:
    """``mjx.put_model`` on this process's device (:func:`device`)."""
    return mjx.put_model(model, device=device())


def blank_data(m: mjx.Model) -> mjx.Data:
    """``mjx.make_data`` on this process's device (:func:`device`): ``qpos0``, zero
    velocity, nothing computed. A controller's state comes from its
    ``make_data(qpos, qvel)``."""
    return mjx.make_data(m, device=device())


def _stages(m: mjx.Model, d: mjx.Data) -> mjx.Data:
    d = mjx.kinematics(m, d)
    d = mjx.com_pos(m, d)
    d = mjx.crb(m, d)
    d = mjx.com_vel(m, d)
    return mjx.rne(m, d)


def ancestor_dofs(m: mjx.Model | mujoco.MjModel, body: int) -> np.ndarray:
    """``(nv,) bool``: the dofs whose motion moves ``body`` (the dofs of its
    ancestors, itself included). Static: read from the model's tree."""
    chain = [body]
    while chain[-1] != 0:
        chain.append(int(m.body_parentid[chain[-1]]))
    return np.isin(np.asarray(m.dof_bodyid), chain)


def frame_jacobian(m: mjx.Model, d: mjx.Data, point: jax.Array, body: int, dofs: np.ndarray) -> jax.Array:
    """``(6, len(dofs))`` world-frame Jacobian ``[J_v; J_ω]`` of ``point`` (world
    coordinates) attached to ``body``, columns of ``dofs``: what ``mjx.jac``
    computes, from the motion axes ``cdof`` of ``com_pos`` and the offset to the
    root subtree's COM,

        J_ω = cdof_ω,   J_v = cdof_v + cdof_ω × (point − c_root)

    with the dofs that do not move ``body`` zeroed by a mask built from the
    model's tree (:func:`ancestor_dofs`) instead of a traced scan over the
    bodies: a few vector operations per frame, where ``mjx.jac``'s
    ``scan.body_tree`` traced and compiled once per frame
    (``benchmarks/compile_times.py``)."""
    mask = ancestor_dofs(m, body)[dofs]
    cdof = d.cdof[dofs]  # (nc, 6): [ω; v] per dof
    offset = point - d.subtree_com[int(m.body_rootid[body])]
    jacp = cdof[:, 3:] + jnp.cross(cdof[:, :3], offset)
    J = jnp.concatenate([jacp.T, cdof[:, :3].T], axis=0)
    return J * jnp.asarray(mask, J.dtype)[None, :]


def compute(
    m: mjx.Model,
    d: mjx.Data,
    frames: tuple[Frame, ...],
    dofs: tuple[int, ...],
    qpos_idx: tuple[int, ...],
    need_dynamics: bool = True,
) -> Kinematics:
    """See the module docstring. ``frames``, ``dofs``, ``qpos_idx`` are static.
    Trees whose bodies in question hold hinge and slide joints only (the
    frames' chains and, with dynamics, :func:`dynamics_bodies`) take
    :func:`chain_kinematics`: those bodies, nothing else of the model."""
    if chains_are_hinges_and_slides(m, frames, dofs if need_dynamics else None):
        return chain_kinematics(m, d, frames, dofs, qpos_idx, need_dynamics)
    d = _stages(m, d) if need_dynamics else mjx.com_pos(m, mjx.kinematics(m, d))
    dofs = np.asarray(dofs)
    pos, rot, jac = [], [], []
    for f in frames:
        if f.kind == "world":
            p, R = jnp.zeros(3, d.qpos.dtype), jnp.eye(3, dtype=d.qpos.dtype)
            J = jnp.zeros((6, len(dofs)), d.qpos.dtype)
        else:
            if f.kind == "body":
                p, R = d.xpos[f.id], d.xmat[f.id].reshape(3, 3)
            else:
                p, R = d.site_xpos[f.id], d.site_xmat[f.id].reshape(3, 3)
            J = frame_jacobian(m, d, p, f.body, dofs)
        pos.append(p)
        rot.append(R)
        jac.append(J)
    nc = len(dofs)
    if need_dynamics:
        M = mjx.full_m(m, d)[np.ix_(dofs, dofs)]
        bias = d.qfrc_bias[dofs]
    else:
        M = jnp.zeros((nc, nc), d.qpos.dtype)
        bias = jnp.zeros((nc,), d.qpos.dtype)
    stack = lambda xs, shape: jnp.stack(xs) if xs else jnp.zeros((0,) + shape, d.qpos.dtype)
    kin = Kinematics(
        stack(pos, (3,)), stack(rot, (3, 3)), stack(jac, (6, nc)), M, bias, d.qpos[np.asarray(qpos_idx)], d.qvel[dofs]
    )
    # in the dtype of the state (MJX may compute in the model's float64 under x64)
    return jax.tree.map(lambda a: a.astype(d.qpos.dtype), kin)


def _ancestors(m: mjx.Model | mujoco.MjModel, bodies) -> list[int]:
    """The given bodies and their ancestors, the world left out, in tree order
    (a body's id is above its parent's)."""
    parent = np.asarray(m.body_parentid)
    out = set()
    for b in bodies:
        b = int(b)
        while b != 0:
            out.add(b)
            b = int(parent[b])
    return sorted(out)


def _chain(m: mjx.Model | mujoco.MjModel, frames: tuple[Frame, ...]) -> list[int]:
    """The bodies from the world to every frame's body, in tree order."""
    return _ancestors(m, [f.body for f in frames])


def dynamics_bodies(m: mjx.Model | mujoco.MjModel, dofs: tuple[int, ...]) -> list[int]:
    """The bodies whose motion and inertia enter the controlled block of the
    inertia matrix and the bias force of ``dofs``: every body moved by one of
    ``dofs`` (the subtrees of their bodies) and the chains above them, in tree
    order. Static."""
    roots = {int(np.asarray(m.dof_bodyid)[i]) for i in dofs}
    moved = [b for b in range(1, int(m.nbody)) if roots.intersection(_ancestors(m, [b]))]
    return _ancestors(m, moved)


def _hinges_and_slides(m: mjx.Model | mujoco.MjModel, bodies) -> bool:
    jnt_type, jnt_body = np.asarray(m.jnt_type), np.asarray(m.jnt_bodyid)
    mocap = np.asarray(m.body_mocapid)
    allowed = (int(mujoco.mjtJoint.mjJNT_HINGE), int(mujoco.mjtJoint.mjJNT_SLIDE))
    for b in bodies:
        if mocap[b] >= 0 or any(int(t) not in allowed for t in jnt_type[jnt_body == b]):
            return False
    return True


def chains_are_hinges_and_slides(
    m: mjx.Model | mujoco.MjModel, frames: tuple[Frame, ...], dofs: tuple[int, ...] | None = None
) -> bool:
    """Whether every body on the frames' chains (and, given ``dofs``, every body
    of :func:`dynamics_bodies`) is moved by hinge and slide joints only (no free
    or ball joint, no mocap body): what :func:`chain_kinematics` computes."""
    bodies = set(_chain(m, frames))
    if dofs is not None:
        bodies |= set(dynamics_bodies(m, dofs))
    return _hinges_and_slides(m, sorted(bodies))


def quaternion_matrix(q: np.ndarray) -> np.ndarray:
    """``(3, 3)`` NumPy rotation of a model quaternion ``[w, x, y, z]`` (static: a constant of the trace)."""
    R = np.zeros(9)
    mujoco.mju_quat2Mat(R, np.asarray(q, np.float64))
    return R.reshape(3, 3)


def _axis_rotation(axis: np.ndarray, angle: jax.Array) -> jax.Array:
    """``exp(angle [axis]×)`` for a unit ``axis`` (static) by Rodrigues' formula;
    ``[axis]×`` in NumPy, a constant of the trace (``rotation.skew`` would stage it)."""
    K = np.array([[0.0, -axis[2], axis[1]], [axis[2], 0.0, -axis[0]], [-axis[1], axis[0], 0.0]])
    K = jnp.asarray(K, angle.dtype)
    return jnp.eye(3, dtype=angle.dtype) + jnp.sin(angle) * K + (1.0 - jnp.cos(angle)) * (K @ K)


class _Joint(NamedTuple):
    dof: int  # model dof
    hinge: bool
    axis: jax.Array  # (3,) world
    anchor: jax.Array  # (3,) world, before the joint acts


def _chain_poses(m, d: mjx.Data, bodies: list[int]):
    """World poses of ``bodies`` (tree order, every ancestor included) and
    their joints' world axes and anchors, as ``mj_kinematics`` defines them
    (:func:`chain_kinematics`)."""
    dtype = d.qpos.dtype
    const = lambda a: jnp.asarray(np.asarray(a, np.float64), dtype)
    qpos, qpos0 = d.qpos, np.asarray(m.qpos0)
    body_pos, body_quat = np.asarray(m.body_pos), np.asarray(m.body_quat)
    jnt_adr, jnt_num = np.asarray(m.body_jntadr), np.asarray(m.body_jntnum)
    jnt_type, jnt_axis, jnt_pos = np.asarray(m.jnt_type), np.asarray(m.jnt_axis), np.asarray(m.jnt_pos)
    jnt_qpos, jnt_dof = np.asarray(m.jnt_qposadr), np.asarray(m.jnt_dofadr)
    parent = np.asarray(m.body_parentid)
    hinge = int(mujoco.mjtJoint.mjJNT_HINGE)
    xpos = {0: jnp.zeros(3, dtype)}
    xrot = {0: jnp.eye(3, dtype=dtype)}
    joints = {}  # body -> its joints, in order
    for b in bodies:
        p = int(parent[b])
        x = xpos[p] + xrot[p] @ const(body_pos[b])
        R = xrot[p] @ const(quaternion_matrix(body_quat[b]))
        joints[b] = []
        for j in range(int(jnt_adr[b]), int(jnt_adr[b]) + int(jnt_num[b])):
            a = R @ const(jnt_axis[j])
            c = x + R @ const(jnt_pos[j])
            dq = qpos[int(jnt_qpos[j])] - const(qpos0[int(jnt_qpos[j])])
            if int(jnt_type[j]) == hinge:
                R = R @ _axis_rotation(np.asarray(jnt_axis[j], np.float64), dq)
                x = c - R @ const(jnt_pos[j])
            else:
                x = x + a * dq
            joints[b].append(_Joint(int(jnt_dof[j]), int(jnt_type[j]) == hinge, a, c))
        xpos[b], xrot[b] = x, R
    return xpos, xrot, joints


def _motion_axis(jnt: _Joint) -> jax.Array:
    """``(6,)`` the joint's unit motion ``[ω; v_O]`` in world coordinates at the
    world origin: ``[a; c × a]`` (hinge), ``[0; a]`` (slide)."""
    if jnt.hinge:
        return jnp.concatenate([jnt.axis, jnp.cross(jnt.anchor, jnt.axis)])
    return jnp.concatenate([jnp.zeros_like(jnt.axis), jnt.axis])


def _cross_motion(V: jax.Array, s: jax.Array) -> jax.Array:
    """``V ×ₘ s`` of spatial motions ``[ω; v]``: ``[ω × s_ω; ω × s_v + v × s_ω]``."""
    w, v = V[:3], V[3:]
    return jnp.concatenate([jnp.cross(w, s[:3]), jnp.cross(w, s[3:]) + jnp.cross(v, s[:3])])


def _cross_force(V: jax.Array, f: jax.Array) -> jax.Array:
    """``V ×_f f`` of a spatial motion and a force ``[n; F]``: ``[ω × n + v × F; ω × F]``."""
    w, v = V[:3], V[3:]
    return jnp.concatenate([jnp.cross(w, f[:3]) + jnp.cross(v, f[3:]), jnp.cross(w, f[3:])])


def _spatial_inertia(mass, com: jax.Array, inertia: jax.Array) -> jax.Array:
    """``(6, 6)`` a body's inertia about the world origin, mapping ``[ω; v_O]`` to
    ``[n_O; F]``: ``[[I_c + m [c]×[c]×ᵀ, m [c]×], [m [c]×ᵀ, m 1]]`` with ``c`` the
    COM and ``I_c`` the world-aligned inertia about it."""
    C = skew(com)
    top = jnp.concatenate([inertia + mass * (C @ C.T), mass * C], axis=1)
    bottom = jnp.concatenate([mass * C.T, mass * jnp.eye(3, dtype=com.dtype)], axis=1)
    return jnp.concatenate([top, bottom], axis=0)


def _chain_dynamics(m, d: mjx.Data, dofs: tuple[int, ...], xpos, xrot, joints) -> tuple[jax.Array, jax.Array]:
    """``M (nc, nc)`` and ``bias (nc,)`` of the controlled ``dofs`` from the poses of
    :func:`_chain_poses` over :func:`dynamics_bodies` (see :func:`chain_kinematics`)."""
    dtype = d.qpos.dtype
    const = lambda a: jnp.asarray(np.asarray(a, np.float64), dtype)
    parent = np.asarray(m.body_parentid)
    bodies = list(joints)  # tree order
    gravity = np.zeros(3) if int(m.opt.disableflags) & int(mujoco.mjtDisableBit.mjDSBL_GRAVITY) else m.opt.gravity
    # forward: velocity V and velocity-product acceleration A (gravity as the base's −g)
    V = {0: jnp.zeros(6, dtype)}
    A = {0: const(np.concatenate([np.zeros(3), -np.asarray(gravity, np.float64)]))}
    axis, inertia, force = {}, {}, {}
    for b in bodies:
        Vb, Ab = V[int(parent[b])], A[int(parent[b])]
        for jnt in joints[b]:
            s = _motion_axis(jnt)
            qd = d.qvel[jnt.dof]
            Ab = Ab + _cross_motion(Vb, s) * qd
            Vb = Vb + s * qd
            axis[jnt.dof] = (b, s)
        V[b], A[b] = Vb, Ab
        com = xpos[b] + xrot[b] @ const(np.asarray(m.body_ipos)[b])
        Ri = xrot[b] @ const(quaternion_matrix(np.asarray(m.body_iquat)[b]))
        Ic = (Ri * const(np.asarray(m.body_inertia)[b])[None, :]) @ Ri.T
        inertia[b] = _spatial_inertia(const(np.asarray(m.body_mass)[b]), com, Ic)
        force[b] = inertia[b] @ Ab + _cross_force(Vb, inertia[b] @ Vb)
    # backward: composite inertias and subtree forces
    for b in reversed(bodies):
        p = int(parent[b])
        if p in inertia:
            inertia[p] = inertia[p] + inertia[b]
            force[p] = force[p] + force[b]
    nc = len(dofs)
    if nc == 0:
        return jnp.zeros((0, 0), dtype), jnp.zeros((0,), dtype)
    S = jnp.stack([axis[i][1] for i in dofs])  # (nc, 6)
    bias = jnp.stack([axis[i][1] @ force[axis[i][0]] for i in dofs])
    F = jnp.stack([inertia[axis[i][0]] @ axis[i][1] for i in dofs])  # (nc, 6): Ic_b(i) s_i
    # M_ij = s_j · Ic_b(i) s_i where b(j) is b(i) or above it (one chain); 0 off the chain
    above = np.zeros((nc, nc))
    same = np.zeros((nc, nc))
    for r, i in enumerate(dofs):
        chain = set(_ancestors(m, [axis[i][0]]))
        for c, j in enumerate(dofs):
            if axis[j][0] == axis[i][0]:
                same[r, c] = 1.0
            elif axis[j][0] in chain:
                above[r, c] = 1.0
    P = F @ S.T  # (nc, nc): P_ij = s_j · Ic_b(i) s_i
    lower = P * const(above)
    M = lower + lower.T + P * const(same)
    M = M + jnp.diag(const(np.asarray(m.dof_armature)[list(dofs)]))
    return M, bias


def chain_kinematics(
    m: mjx.Model | mujoco.MjModel,
    d: mjx.Data,
    frames: tuple[Frame, ...],
    dofs: tuple[int, ...],
    qpos_idx: tuple[int, ...],
    need_dynamics: bool = False,
) -> Kinematics:
    """Frame poses and Jacobians (and, with ``need_dynamics``, the inertia
    matrix and bias force) of a hinge-and-slide tree, computed along the
    bodies that enter them only.

    Poses as ``mj_kinematics`` defines them: a body at ``x_p + R_p b``,
    ``R_p R(b_quat)`` from its parent; each of its joints, in order, with world
    axis ``a = R a_j`` and anchor ``c = x + R p_j`` taken before it acts, turns
    the body about ``c`` by ``q − q0`` (hinge) or moves it along ``a`` by
    ``q − q0`` (slide). A frame at point ``p`` has the Jacobian column
    ``[a × (p − c); a]`` (hinge) or ``[a; 0]`` (slide) for each joint on its
    chain, zero for the others (``mj_jac``).

    Dynamics over :func:`dynamics_bodies`, in spatial vectors ``[ω; v_O]`` at the
    world origin: joint motion axes ``s = [a; c × a]`` (hinge), ``[0; a]``
    (slide); body velocities ``V_b = V_p + Σ s q̇``; velocity-product
    accelerations ``A_b = A_p + Σ (V ×ₘ s) q̇`` (``V`` taken before each joint),
    ``A_world = [0; −g]``; body forces ``f_b = I_b A_b + V_b ×_f I_b V_b``
    summed over subtrees; ``bias_i = s_iᵀ f_b(i)`` (``qfrc_bias``: gravity,
    Coriolis, centrifugal) and ``M_ij = s_jᵀ I^c_b(i) s_i`` for ``j`` on the
    chain of ``i`` (composite-rigid-body inertia ``I^c``), armature added on the
    diagonal (``mj_fullM``). Without ``need_dynamics``, ``M`` and ``bias`` are
    zeros."""
    dtype = d.qpos.dtype
    bodies = set(_chain(m, frames))
    if need_dynamics:
        bodies |= set(dynamics_bodies(m, dofs))
    xpos, xrot, joints = _chain_poses(m, d, sorted(bodies))
    const = lambda a: jnp.asarray(np.asarray(a, np.float64), dtype)
    parent = np.asarray(m.body_parentid)
    column = {int(v): i for i, v in enumerate(dofs)}  # model dof -> controlled column
    nc = len(dofs)
    pos, rot, jac = [], [], []
    for f in frames:
        if f.kind == "world":
            p, R = jnp.zeros(3, dtype), jnp.eye(3, dtype=dtype)
        elif f.kind == "site":
            p = xpos[f.body] + xrot[f.body] @ const(np.asarray(m.site_pos)[f.id])
            R = xrot[f.body] @ const(quaternion_matrix(np.asarray(m.site_quat)[f.id]))
        else:
            p, R = xpos[f.id], xrot[f.id]
        cols = [jnp.zeros(6, dtype)] * nc
        b = int(f.body)
        while b != 0:
            for jnt in joints[b]:
                if jnt.dof in column:
                    cols[column[jnt.dof]] = (
                        jnp.concatenate([jnp.cross(jnt.axis, p - jnt.anchor), jnt.axis])
                        if jnt.hinge
                        else jnp.concatenate([jnt.axis, jnp.zeros(3, dtype)])
                    )
            b = int(parent[b])
        pos.append(p)
        rot.append(R)
        jac.append(jnp.stack(cols, axis=1) if nc else jnp.zeros((6, 0), dtype))
    if need_dynamics:
        M, bias = _chain_dynamics(m, d, dofs, xpos, xrot, joints)
    else:
        M, bias = jnp.zeros((nc, nc), dtype), jnp.zeros((nc,), dtype)
    stack = lambda xs, shape: jnp.stack(xs) if xs else jnp.zeros((0,) + shape, dtype)
    return Kinematics(
        stack(pos, (3,)),
        stack(rot, (3, 3)),
        stack(jac, (6, nc)),
        M,
        bias,
        d.qpos[np.asarray(qpos_idx)],
        d.qvel[np.asarray(dofs)],
    )


class VehicleKinematics(NamedTuple):
    """What the AUV controller reads from MJX (one vehicle).

    Attributes:
        pos, rot: ``(F, 3)``, ``(F, 3, 3)`` world poses of the registered frames.
        twist: ``(6,)`` the vehicle body's ``[v; ω]`` (origin velocity), world frame.
        B: ``(6, nt)`` actuation matrix in the body frame: column ``i`` is the
            wrench ``[f; τ]`` about the body origin per unit command of thruster
            ``i``, ``[R g_f; p × R g_f + R g_τ]`` with ``R`` the site's rotation
            relative to the body, ``p`` its position, ``g`` the actuator's gear
            (``[0 0 1 0 0 0]``: thrust along the site's z-axis, ``[d_i; p_i × d_i]``).
        f_prev: ``(nt,)`` the thrusters' current commands (``data.ctrl``).
    """

    pos: jax.Array
    rot: jax.Array
    twist: jax.Array
    B: jax.Array
    f_prev: jax.Array


def compute_vehicle(
    m: mjx.Model,
    d: mjx.Data,
    frames: tuple[Frame, ...],
    body: int,
    dof: int,
    sites: tuple[int, ...],
    actuators: tuple[int, ...],
    gears: np.ndarray,
) -> VehicleKinematics:
    """Vehicle kinematics; ``body`` has a free joint whose dofs start at ``dof``."""
    d = mjx.kinematics(m, d)
    dtype = d.qpos.dtype
    pos, rot = [], []
    for f in frames:
        if f.kind == "world":
            pos.append(jnp.zeros(3, dtype))
            rot.append(jnp.eye(3, dtype=dtype))
        elif f.kind == "body":
            pos.append(d.xpos[f.id])
            rot.append(d.xmat[f.id].reshape(3, 3))
        else:
            pos.append(d.site_xpos[f.id])
            rot.append(d.site_xmat[f.id].reshape(3, 3))
    R_b, p_b = d.xmat[body].reshape(3, 3), d.xpos[body]
    sites = np.asarray(sites)
    R_s = R_b.T @ d.site_xmat[sites].reshape(-1, 3, 3)  # (nt, 3, 3) site in body
    p_s = (d.site_xpos[sites] - p_b) @ R_b  # (nt, 3) in body
    g = jnp.asarray(gears, dtype)
    force = jnp.einsum("tij,tj->ti", R_s, g[:, :3])
    torque = jnp.cross(p_s, force) + jnp.einsum("tij,tj->ti", R_s, g[:, 3:])
    B = jnp.concatenate([force, torque], axis=1).T
    qv = d.qvel[dof : dof + 6]
    twist = jnp.concatenate([qv[:3], R_b @ qv[3:]])  # free joint: linear in world, angular in body
    kin = VehicleKinematics(jnp.stack(pos), jnp.stack(rot), twist, B, d.ctrl[np.asarray(actuators)])
    return jax.tree.map(lambda a: a.astype(dtype), kin)


def __getattr__(name):
    if name == "make_data":  # the one make_data is a built controller's method
        warnings.warn(
            "qpjax.kinematics.make_data is now qpjax.kinematics.blank_data "
            "(a controller's state: controller.make_data(qpos, qvel))",
            DeprecationWarning,
            stacklevel=2,
        )
        return blank_data
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
