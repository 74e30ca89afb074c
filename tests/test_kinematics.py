"""MJX kinematics (qpjax.kinematics) against MuJoCo's C functions, float64."""

import jax
import mujoco
import numpy as np
import pytest
from mujoco import mjx

import qpjax
from qpjax import kinematics
from qpjax.context import State, body_jacobian

FRAMES = ["link3", "link7", "hand", "tcp", "flange"]


@pytest.fixture(scope="module")
def panda():
    m = qpjax.models.panda()
    frames = tuple(kinematics.frame(m, f) for f in FRAMES)
    dofs, qpos_idx = kinematics.joint_dofs(m, None)
    mm = mjx.put_model(m)
    fn = jax.jit(
        lambda qpos, qvel: kinematics.compute(
            mm, mjx.make_data(mm).replace(qpos=qpos, qvel=qvel), frames, tuple(dofs), tuple(qpos_idx)
        )
    )
    return m, frames, fn


def _c_reference(m, qpos, qvel, frames):
    d = mujoco.MjData(m)
    d.qpos[:], d.qvel[:] = qpos, qvel
    mujoco.mj_forward(m, d)
    out = []
    for f in frames:
        jacp, jacr = np.zeros((3, m.nv)), np.zeros((3, m.nv))
        if f.kind == "body":
            mujoco.mj_jacBody(m, d, jacp, jacr, f.id)
            pos, rot = d.xpos[f.id], d.xmat[f.id].reshape(3, 3)
        else:
            mujoco.mj_jacSite(m, d, jacp, jacr, f.id)
            pos, rot = d.site_xpos[f.id], d.site_xmat[f.id].reshape(3, 3)
        out.append((pos.copy(), rot.copy(), np.vstack([jacp, jacr])))
    M = np.zeros((m.nv, m.nv))
    mujoco.mj_fullM(m, d, M)
    return out, M, d.qfrc_bias.copy()


def test_kinematics_match_mujoco_c(panda):
    m, frames, fn = panda
    rng = np.random.default_rng(0)
    for _ in range(5):
        qpos = rng.uniform(m.jnt_range[:, 0], m.jnt_range[:, 1])
        qvel = rng.normal(size=m.nv)
        kin = fn(qpos, qvel)
        ref, M, bias = _c_reference(m, qpos, qvel, frames)
        for i, (p, R, J) in enumerate(ref):
            np.testing.assert_allclose(kin.pos[i], p, atol=1e-9)
            np.testing.assert_allclose(kin.rot[i], R, atol=1e-9)
            np.testing.assert_allclose(kin.jac[i], J, atol=1e-9)
        np.testing.assert_allclose(kin.M, M, atol=1e-9)
        np.testing.assert_allclose(kin.bias, bias, atol=1e-9)
        np.testing.assert_allclose(kin.q, qpos)
        np.testing.assert_allclose(kin.qdot, qvel)


def test_jacobians_match_finite_differences_of_poses(panda):
    """J q̇ equals the derivative of the frame's position and orientation along q̇."""
    m, frames, fn = panda
    rng = np.random.default_rng(1)
    qpos = rng.uniform(m.jnt_range[:, 0], m.jnt_range[:, 1]) * 0.8
    dq = rng.normal(size=m.nv)
    eps = 1e-6
    k0, kp, km = fn(qpos, dq * 0), fn(qpos + eps * dq, dq * 0), fn(qpos - eps * dq, dq * 0)
    for i in range(len(frames)):
        v_fd = (kp.pos[i] - km.pos[i]) / (2 * eps)
        dR = (kp.rot[i] - km.rot[i]) / (2 * eps)
        W = dR @ np.asarray(k0.rot[i]).T  # = [ω]×
        w_fd = np.array([W[2, 1], W[0, 2], W[1, 0]])
        twist = np.asarray(k0.jac[i]) @ dq
        np.testing.assert_allclose(twist[:3], v_fd, atol=1e-6)
        np.testing.assert_allclose(twist[3:], w_fd, atol=1e-6)


def test_root_and_reference_jacobian(panda):
    """Relative twist in a reference frame, against C: J_rel = Rᵀ_ref (J_b(p_b) − J_root(p_b))."""
    m, frames, fn = panda
    rng = np.random.default_rng(2)
    qpos = rng.uniform(m.jnt_range[:, 0], m.jnt_range[:, 1])
    kin = fn(qpos, np.zeros(m.nv))
    body, root, ref = FRAMES.index("tcp"), FRAMES.index("link3"), FRAMES.index("link7")
    J = np.asarray(body_jacobian(State(kin, 0.01), body, root, ref))
    d = mujoco.MjData(m)
    d.qpos[:] = qpos
    mujoco.mj_forward(m, d)
    p_b = d.site_xpos[frames[body].id]
    jb, jr = [np.zeros((3, m.nv)) for _ in range(2)], [np.zeros((3, m.nv)) for _ in range(2)]
    mujoco.mj_jac(m, d, jb[0], jb[1], p_b, frames[body].body)
    mujoco.mj_jac(m, d, jr[0], jr[1], p_b, frames[root].id)
    R = d.xmat[frames[ref].id].reshape(3, 3)
    expected = np.vstack([R.T @ (jb[0] - jr[0]), R.T @ (jb[1] - jr[1])])
    np.testing.assert_allclose(J, expected, atol=1e-9)
    # joints above the root (joint1..joint3 move link3) do not enter
    np.testing.assert_allclose(J[:, :3], 0.0, atol=1e-12)


def test_unknown_names_list_valid_ones():
    m = qpjax.models.arm3()
    with pytest.raises(ValueError, match="bodies: .*link1.*sites: tip"):
        kinematics.frame(m, "nope")
    with pytest.raises(ValueError, match="valid joints: yaw, shoulder, elbow"):
        kinematics.joint_dofs(m, ["yaw", "knee"])


BRANCHED = """
<mujoco>
  <worldbody>
    <body name="base" pos="0 0 1">
      <freejoint/>
      <geom type="box" size=".2 .1 .05" mass="4"/>
      <body name="l1" pos=".2 0 0">
        <joint name="l1" axis="0 1 0"/>
        <geom type="capsule" fromto="0 0 0 .3 0 0" size=".03"/>
        <body name="l2" pos=".3 0 0">
          <joint name="l2" axis="0 0 1"/>
          <geom type="capsule" fromto="0 0 0 .25 0 0" size=".03"/>
          <site name="left" pos=".25 0 0"/>
        </body>
      </body>
      <body name="r1" pos="-.2 0 0">
        <joint name="r1" type="slide" axis="1 0 0"/>
        <geom type="capsule" fromto="0 0 0 -.3 0 0" size=".03"/>
        <body name="r2" pos="-.3 0 0" euler="0 30 0">
          <joint name="r2" axis="1 1 0"/>
          <geom type="capsule" fromto="0 0 0 -.25 0 0" size=".03"/>
          <site name="right" pos="-.25 .05 0"/>
        </body>
      </body>
    </body>
  </worldbody>
</mujoco>
"""


def test_branched_tree_jacobians_match_mujoco_c():
    """A floating base with two branches (hinges and a slide): each frame's
    Jacobian is C's ``mj_jac`` on every dof (the other branch's columns zero),
    and on a subset of controlled joints its columns."""
    m = mujoco.MjModel.from_xml_string(BRANCHED)
    frames = tuple(kinematics.frame(m, f) for f in ("left", "right", "l1", "base"))
    mm = mjx.put_model(m)
    rng = np.random.default_rng(3)
    qpos = m.qpos0.copy()
    qpos[:3] += rng.normal(size=3)
    quat = rng.normal(size=4)
    qpos[3:7] = quat / np.linalg.norm(quat)
    qpos[7:] = rng.normal(size=m.nq - 7)
    for joints in (None, ["l2", "r1"]):
        dofs, qpos_idx = kinematics.joint_dofs(m, joints)
        kin = jax.jit(
            lambda q: kinematics.compute(
                mm, mjx.make_data(mm).replace(qpos=q), frames, tuple(dofs), tuple(qpos_idx), need_dynamics=False
            )
        )(qpos)
        ref, _, _ = _c_reference(m, qpos, np.zeros(m.nv), frames)
        for i, (_, _, J) in enumerate(ref):
            np.testing.assert_allclose(kin.jac[i], J[:, dofs], atol=1e-9, err_msg=f"frame {i}, joints {joints}")
    left = kinematics.ancestor_dofs(m, frames[0].body)
    assert left.tolist() == [True] * 6 + [True, True, False, False]


CHAINS = """
<mujoco>
  <worldbody>
    <body name="base" pos="0.1 -0.2 0.3" quat="0.9 0.1 0.3 -0.2">
      <body name="l1" pos=".2 0 .1" euler="10 20 30">
        <joint name="a" axis="0 1 0" pos="0.05 0 0.02"/>
        <joint name="b" type="slide" axis="1 1 0" ref="0.2"/>
        <joint name="c" axis="1 0 1" pos="0 0.03 0"/>
        <geom type="capsule" fromto="0 0 0 .3 0 0" size=".03"/>
        <body name="l2" pos=".3 0 0">
          <joint name="d" axis="0 0 1" ref="0.4"/>
          <geom type="capsule" fromto="0 0 0 .25 0 0" size=".03"/>
          <site name="tip" pos=".25 .02 0" euler="5 -40 15"/>
        </body>
      </body>
      <body name="side" pos="0 .3 0">
        <joint name="e" type="slide" axis="0 0 1"/>
        <geom type="sphere" size=".05"/>
      </body>
    </body>
  </worldbody>
</mujoco>
"""


@pytest.mark.parametrize(
    "model, names",
    [
        (lambda: qpjax.models.panda(), ("link3", "hand", "tcp", "link7")),
        (lambda: qpjax.models.load("servo_arm"), None),
        (lambda: mujoco.MjModel.from_xml_string(CHAINS), ("tip", "l1", "side", "base")),
    ],
    ids=["panda", "servo_arm", "multi-joint-bodies"],
)
def test_chain_kinematics_match_mujoco_c(model, names):
    """:func:`qpjax.kinematics.chain_kinematics` (the velocity controllers' path:
    hinge and slide chains, no dynamics): poses and Jacobians of bodies and sites
    against C's ``mj_kinematics`` / ``mj_jac``, on random configurations, over all
    joints and over a subset (other columns left out), joint ``ref`` offsets and
    bodies with several joints included."""
    m = model()
    if names is None:  # every site and the last body of the model
        names = [mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_SITE, i) for i in range(m.nsite)]
        names.append(mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_BODY, m.nbody - 1))
    frames = tuple(kinematics.frame(m, f) for f in names)
    assert kinematics.chains_are_hinges_and_slides(m, frames)
    mm = kinematics.put_model(kinematics.controller_model(m))  # the controller's device model
    rng = np.random.default_rng(5)
    joints = [mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_JOINT, j) for j in range(m.njnt)]
    for subset in (None, joints[::2]):
        dofs, qpos_idx = kinematics.joint_dofs(m, subset)
        fn = jax.jit(
            lambda q: kinematics.chain_kinematics(
                mm, mjx.make_data(mm).replace(qpos=q), frames, tuple(dofs), tuple(qpos_idx)
            )
        )
        for _ in range(3):
            qpos = m.qpos0 + rng.uniform(-1.5, 1.5, size=m.nq)
            kin = fn(qpos)
            ref, _, _ = _c_reference(m, qpos, np.zeros(m.nv), frames)
            for i, (p, R, J) in enumerate(ref):
                np.testing.assert_allclose(kin.pos[i], p, atol=1e-9, err_msg=names[i])
                np.testing.assert_allclose(kin.rot[i], R, atol=1e-9, err_msg=names[i])
                np.testing.assert_allclose(kin.jac[i], J[:, dofs], atol=1e-9, err_msg=names[i])


def test_a_free_or_ball_joint_takes_mjx_kinematics():
    m = mujoco.MjModel.from_xml_string(BRANCHED)
    assert not kinematics.chains_are_hinges_and_slides(m, (kinematics.frame(m, "left"),))
    arm = qpjax.models.arm3()
    assert kinematics.chains_are_hinges_and_slides(arm, (kinematics.frame(arm, "tip"),))


TREE = """
<mujoco>
  <option gravity="0.3 -1 -9"/>
  <worldbody>
    <body name="ball" pos="1 1 1"><freejoint/><geom type="sphere" size=".1"/></body>
    <body name="base" pos="0.1 -0.2 0.3" quat="0.9 0.1 0.3 -0.2">
      <joint name="z" axis="0 0 1"/>
      <geom type="box" size=".1 .1 .1" mass="2"/>
      <body name="l1" pos=".2 0 .1" euler="10 20 30">
        <joint name="a" axis="0 1 0" pos="0.05 0 0.02" armature="0.1"/>
        <joint name="b" type="slide" axis="1 1 0" ref="0.2" armature="0.02"/>
        <geom type="capsule" fromto="0 0 0 .3 0 0" size=".03"/>
        <body name="l2" pos=".3 0 0">
          <joint name="d" axis="0 0 1" ref="0.4"/>
          <geom type="box" size=".1 .05 .02" pos=".1 0 0" euler="10 0 20"/>
          <site name="tip" pos=".2 0 .01"/>
        </body>
        <body name="l3" pos=".3 0 0">
          <joint name="e" axis="1 0 0"/>
          <geom type="ellipsoid" size=".1 .05 .02" pos=".1 .1 0" euler="10 40 20"/>
        </body>
      </body>
    </body>
  </worldbody>
</mujoco>
"""


@pytest.mark.parametrize(
    "xml, frame_names",
    [
        (None, ("tcp",)),
        (CHAINS, ("tip",)),
        (TREE, ("tip",)),
        pytest.param(BRANCHED, ("left",), marks=pytest.mark.slow),  # MJX's stages: the longest compile here
    ],
    ids=["panda", "multi-joint-bodies", "branches-and-a-free-body", "free-base"],
)
def test_dynamics_match_mujoco_c(xml, frame_names):
    """The controlled block of the inertia matrix and the bias force that
    :func:`qpjax.kinematics.compute` returns with dynamics, against C's
    ``mj_fullM`` and ``qfrc_bias`` on random configurations and velocities:
    over all hinge and slide joints and over a subset (bodies the subset does
    not move left out, the others' velocities still entering the bias),
    through :func:`chain_kinematics` for hinge-and-slide trees (multi-joint
    bodies, ``ref`` offsets, armature, a tilted gravity, branches, a free body
    elsewhere in the scene) and through MJX's stages for a free base; in
    float64 and in float32."""
    m = qpjax.models.panda() if xml is None else mujoco.MjModel.from_xml_string(xml)
    frames = tuple(kinematics.frame(m, f) for f in frame_names)
    mm = kinematics.put_model(kinematics.controller_model(m))
    rng = np.random.default_rng(7)
    joints = [mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_JOINT, j) for j in range(m.njnt) if m.jnt_type[j] >= 2]
    for subset in (joints, joints[1::2]):
        dofs, qpos_idx = kinematics.joint_dofs(m, subset)
        chain = kinematics.chains_are_hinges_and_slides(m, frames, tuple(dofs))
        assert chain == (xml is not BRANCHED)
        fn = jax.jit(
            lambda q, v: kinematics.compute(
                mm, mjx.make_data(mm).replace(qpos=q, qvel=v), frames, tuple(dofs), tuple(qpos_idx), True
            )
        )
        for _ in range(3):
            qpos = m.qpos0 + rng.uniform(-1.5, 1.5, size=m.nq)
            free = np.asarray(m.jnt_qposadr)[np.asarray(m.jnt_type) == mujoco.mjtJoint.mjJNT_FREE]
            for a in free:
                qpos[a + 3 : a + 7] /= np.linalg.norm(qpos[a + 3 : a + 7])
            qvel = 2.0 * rng.normal(size=m.nv)
            ref, M, bias = _c_reference(m, qpos, qvel, frames)
            kin = fn(qpos, qvel)
            np.testing.assert_allclose(kin.M, M[np.ix_(dofs, dofs)], atol=1e-10)
            np.testing.assert_allclose(kin.bias, bias[dofs], atol=1e-10)
            np.testing.assert_allclose(kin.jac[0], ref[0][2][:, dofs], atol=1e-10)
            kin32 = fn(qpos.astype(np.float32), qvel.astype(np.float32))
            assert kin32.M.dtype == kin32.bias.dtype == np.float32
            scale = 1.0 + np.abs(bias).max()
            np.testing.assert_allclose(kin32.M, M[np.ix_(dofs, dofs)], atol=2e-5 * (1.0 + np.abs(M).max()))
            np.testing.assert_allclose(kin32.bias, bias[dofs], atol=2e-5 * scale)
