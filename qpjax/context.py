"""What tasks and constraints see: the static build context and the traced state."""

import warnings
from dataclasses import dataclass, field
from typing import NamedTuple

import jax
import jax.numpy as jnp
import mujoco
import numpy as np

from qpjax import kinematics
from qpjax.errors import ModelError
from qpjax.kinematics import Frame, Kinematics, VehicleKinematics
from qpjax.rotation import skew


class FrameRegistry:
    """Frames (bodies, sites, the world) that tasks and constraints ask for, by name,
    in a static order: a frame's index into the kinematics' ``pos``/``rot`` arrays."""

    model: mujoco.MjModel
    frames: dict

    def frame_index(self, name: str) -> int:
        """Index of a frame into the kinematics' ``pos``/``rot``; registers it on
        first use (:func:`qpjax.kinematics.frame` resolves the name)."""
        if name not in self.frames:
            self.frames[name] = kinematics.frame(self.model, name)
        return list(self.frames).index(name)

    def body_frame_index(self, body: int) -> int:
        """Index of body ``body``'s frame (by id; the world for 0), as
        :meth:`frame_index` gives it; an unnamed body registers as ``"body <id>"``."""
        if body == 0:
            return self.frame_index("world")
        name = mujoco.mj_id2name(self.model, mujoco.mjtObj.mjOBJ_BODY, body)
        if name:
            return self.frame_index(name)
        key = f"body {body}"
        self.frames.setdefault(key, Frame("body", body, body))
        return list(self.frames).index(key)

    def frame(self, name: str) -> int:
        """Deprecated name of :meth:`frame_index` (``kinematics.frame`` returns a ``Frame``)."""
        warnings.warn("ctx.frame(name) is now ctx.frame_index(name)", DeprecationWarning, stacklevel=2)
        return self.frame_index(name)


@dataclass
class BuildContext(FrameRegistry):
    """Static facts about the robot, shared by every task and constraint of a controller.

    Attributes:
        model: the MuJoCo model.
        dt: control period (s).
        joints: names of the controlled joints, in the order of ``v`` and ``τ``.
        dofs, qpos_idx: their dof and qpos indices.
        frames: every frame a task or constraint asked for, by name (static order).
    """

    model: mujoco.MjModel
    dt: float
    joints: tuple[str, ...]
    dofs: tuple[int, ...]
    qpos_idx: tuple[int, ...]
    frames: dict[str, Frame] = field(default_factory=dict)

    @property
    def nc(self) -> int:
        return len(self.dofs)

    def joint_subset(self, joints) -> np.ndarray:
        """Indices into the controlled joints of a subset given by name (None: all)."""
        if joints is None:
            return np.arange(self.nc)
        idx = []
        for j in joints:
            if j not in self.joints:
                raise ModelError(f"joint {j!r} is not a controlled joint; controlled: {', '.join(self.joints)}")
            idx.append(self.joints.index(j))
        if len(set(idx)) != len(idx):
            raise ModelError(f"duplicate joints in {list(joints)}")
        return np.asarray(idx)


class State(NamedTuple):
    """Traced quantities a task or constraint reads (one robot; vmapped for a batch)."""

    kin: Kinematics
    dt: float


@dataclass
class VehicleContext(FrameRegistry):
    """Static facts about the vehicle, shared by every task and constraint of an
    :class:`qpjax.AUVController`.

    Attributes:
        model: the MuJoCo model.
        dt: control period (s).
        body, dof: the vehicle body and the first dof of its free joint.
        thrusters, actuators, sites, gears: the thrusters (names, actuator and
            site indices, gears), in the order of the thrust commands.
        frames: every frame a task or constraint asked for, by name (static order).
    """

    model: mujoco.MjModel
    dt: float
    body: int
    dof: int
    thrusters: tuple[str, ...]
    actuators: tuple[int, ...]
    sites: tuple[int, ...]
    gears: np.ndarray
    frames: dict[str, Frame] = field(default_factory=dict)

    @property
    def nt(self) -> int:
        return len(self.thrusters)


class VehicleState(NamedTuple):
    """Traced quantities a vehicle task or constraint reads (one vehicle)."""

    kin: VehicleKinematics
    dt: float


def body_jacobian(state: State, body: int, root: int, reference: int) -> jax.Array:
    """``(6, nc)`` twist of ``body``'s origin relative to ``root``, expressed in the
    orientation of ``reference``: ``Rᵀ_ref [J_v,b − J_v,r + [p_b − p_r]× J_ω,r ; J_ω,b − J_ω,r]``.
    Joints above both ``root`` and ``body`` cancel, so only those between them enter."""
    k = state.kin
    J_b, J_r = k.jac[body], k.jac[root]
    Jv = J_b[:3] - J_r[:3] + skew(k.pos[body] - k.pos[root]) @ J_r[3:]
    Jw = J_b[3:] - J_r[3:]
    R = k.rot[reference]
    return jnp.concatenate([R.T @ Jv, R.T @ Jw], axis=0)
