"""ArmReach: a shipped arm with torque actuators reaches random poses of its tool site.

Robots (``robot=``): ``"panda"`` (default), the 7-DoF Panda reaching TCP
*poses* (site ``tcp``); ``"arm3"``, the 3-joint test arm reaching *positions* of
its site ``tip`` (3 joints cannot also set an orientation) — the CPU-sized
version of the task; ``"arm3_scene"``, the same arm among obstacles (a
pedestal, a ball, a block: ``arm3_scene.xml``), through which the physics lets
it pass (its geoms do not collide) while ``metrics["contact"]`` counts the
steps that end with a link inside one (or in link1; the pairs of
:data:`OBSTACLE_PAIRS`, by :func:`qpjax.distance.least_distance`, at the geom
poses of the step's last physics substep, as the observation's site pose).

Pure JAX core in brax / MuJoCo Playground form: ``reset(rng) -> EnvState``,
``step(state, action) -> EnvState``; jit and vmap it.

* **Action** ``a ∈ [-1, 1]ⁿ``: joint torques ``τ = a ⊙ τ_max`` (the motors'
  ``ctrlrange``; Panda: 87 N·m on joints 1–4, 12 N·m on 5–7), held for one control
  period of ``control_dt`` = 10 ms (5 physics steps of 2 ms). No gravity
  compensation: a torque policy must learn it (see ``qpjax.envs.action_layer`` for
  the task-space action).
* **Target**: the TCP pose at a random configuration ``q_home + U(-0.5, 0.5)``
  rad per joint (so it is reachable); the start is ``q_home + U(-0.1, 0.1)``.
* **Observation** (``2n + 16`` = 30 for the Panda; position reach ``2n + 7`` = 13
  for arm3): ``q`` (n), ``q̇`` (n), site position (3), [site rotation's
  first two columns (6)], position error ``p* − p`` (3), [orientation error
  ``log(R* Rᵀ)`` (3)], the remaining episode fraction (1), all in the world frame.
* **Reward** per step: ``−‖e_p‖ − 0.2 ‖e_r‖ − 0.001 ‖τ/τ_max‖² + 1[success]``, with
  ``e_p`` in metres and ``e_r`` in radians (no ``e_r`` term for a position reach);
  with ``precision_bonus = w > 0`` also ``+ w (1 − tanh(‖e_p‖ / 2 cm))``, a bonus
  whose slope is largest within a few centimetres of the target, where the linear
  term's is small beside the noise of the return.
* **Success**: ``‖e_p‖ < 1 cm`` and (pose reach) ``‖e_r‖ < 0.1 rad``. ``metrics["success"]``
  is the success at the episode's last step (0 before it), so brax's episode sum
  of it is the success rate; ``metrics["success_now"]`` is the running one.
* **Violations** (``qpjax.envs.common``): ``metrics["saturation"]`` (a torque
  clipped), ``"range_violation"`` (a joint past its range), ``"velocity_violation"``
  (past the model's ``velocity_limit``) and, among obstacles, ``"contact"``: 1.0 on a
  step that broke the limit, for training to count.
* **Done**: the episode ends after ``episode_seconds`` (truncation, counted in
  ``info["t"]``); it terminates early only if the physics state turns non-finite.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import mujoco
from mujoco import mjx

from qpjax import distance, kinematics, models, rotation
from qpjax.constraints.collision import geom_pair_ids
from qpjax.constraints.joint import joint_velocity_limits
from qpjax.envs.common import (
    POSITION_TOLERANCE,
    VELOCITY_TOLERANCE,
    TaskEnv,
    control_steps,
    finish_step,
    saturated,
)
from qpjax.envs.state import EnvState
from qpjax.errors import ConfigurationError
from qpjax.scenarios import ARM3_SCENE_PAIRS

SUCCESS_POSITION = 0.01  # m
SUCCESS_ORIENTATION = 0.1  # rad
PRECISION_SCALE = 0.02  # m, of the precision bonus
# robot -> (shipped model, tool site, whether the target includes an orientation)
ROBOTS = {"panda": ("panda", "tcp", True), "arm3": ("arm3", "tip", False), "arm3_scene": ("arm3_scene", "tip", False)}
# robot -> the geom pairs whose contact is counted (``metrics["contact"]``) and that
# an action layer keeps apart
OBSTACLE_PAIRS = {"arm3_scene": ARM3_SCENE_PAIRS}


class ArmReach(TaskEnv):
    """The arm-reaching task with joint-torque actions.

    Args:
        robot: a key of :data:`ROBOTS` (``"panda"``: pose reach; ``"arm3"``: position reach).
        control_dt: control period (s); a multiple of the model's 2 ms step.
        episode_seconds: episode length (s).
        target_range: half-width (rad) of the joint box the target pose is drawn from.
        differentiable: physics without MJX's constraint solver (the joint limits'
            only user), so that reverse mode (``qpjax.envs.apg``) differentiates the
            step; the joint limits are then the QP layer's alone.
        precision_bonus: weight of the near-target reward term (module docstring).
    """

    def __init__(
        self,
        robot: str = "panda",
        control_dt: float = 0.01,
        episode_seconds: float = 3.0,
        target_range: float = 0.5,
        differentiable: bool = False,
        precision_bonus: float = 0.0,
    ):
        if robot not in ROBOTS:
            raise ConfigurationError(f"robot must be one of {sorted(ROBOTS)}, got {robot!r}")
        model_name, self.site_name, self.orientation = ROBOTS[robot]
        self.robot = robot
        self.model = models.load(model_name)
        if differentiable:
            # no constraint solver in the physics: reverse mode cannot go through MJX's
            # (a while loop), and with one iteration of it the reward after a step had a
            # zero gradient in the torques; its only constraints here are the joint
            # limits, which the QP layer keeps as hard constraints
            self.model.opt.disableflags |= int(mujoco.mjtDisableBit.mjDSBL_CONSTRAINT)
        self.mjx_model = kinematics.put_model(self.model)
        self.n_substeps, self.episode_steps = control_steps(self.model, control_dt, episode_seconds)
        self.control_dt = float(control_dt)
        self.target_range = float(target_range)
        self.precision_bonus = float(precision_bonus)
        self.site = mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_SITE, self.site_name)
        self.q_home = jnp.asarray(self.model.key_qpos[0])
        self.q_low = jnp.asarray(self.model.jnt_range[:, 0])
        self.q_high = jnp.asarray(self.model.jnt_range[:, 1])
        self.torque_max = jnp.asarray(self.model.actuator_ctrlrange[:, 1])
        self.torque_range = jnp.asarray(self.model.actuator_ctrlrange.T)
        self.action_scale = self.torque_max
        self.limited = jnp.asarray(self.model.jnt_limited.astype(bool))
        limits = joint_velocity_limits(self.model)  # every joint is a hinge: one dof a joint
        self.velocity_limit = None if limits is None else jnp.asarray([limits[j] for j in range(self.model.njnt)])
        self.obstacle_pairs = OBSTACLE_PAIRS.get(robot)
        self._least_distance = (
            None
            if self.obstacle_pairs is None
            else distance.least_distance(self.model, geom_pair_ids(self.model, self.obstacle_pairs))
        )

    @property
    def observation_size(self) -> int:
        return 2 * self.model.nq + (16 if self.orientation else 7)

    def tcp_pose(self, data: mjx.Data):
        return data.site_xpos[self.site], data.site_xmat[self.site].reshape(3, 3)

    def reset(self, rng: jax.Array) -> EnvState:
        k_target, k_start = jax.random.split(rng)
        dtype = self.q_home.dtype
        n = self.model.nq
        q_target = self._clip_q(self.q_home + jax.random.uniform(k_target, (n,), dtype, -1, 1) * self.target_range)
        blank = kinematics.blank_data(self.mjx_model)
        p_target, R_target = self.tcp_pose(mjx.kinematics(self.mjx_model, blank.replace(qpos=q_target)))
        q0 = self._clip_q(self.q_home + jax.random.uniform(k_start, (n,), dtype, -0.1, 0.1))
        # kinematics only: the observation needs the TCP pose, and mjx.step recomputes the rest
        data = mjx.kinematics(self.mjx_model, blank.replace(qpos=q0))
        info = {
            "target_position": p_target,
            "target_orientation": rotation.matrix_to_quaternion(R_target),
            "t": jnp.zeros((), jnp.int32),
        }
        obs, e_p, e_r = self._observe(data, info)
        zero = jnp.zeros((), dtype)
        metrics = {
            "position_error": jnp.linalg.norm(e_p),
            "orientation_error": jnp.linalg.norm(e_r),
            "success": zero,
            "success_now": zero,
            "saturation": zero,
            "range_violation": zero,
        }
        if self.velocity_limit is not None:
            metrics["velocity_violation"] = zero
        if self._least_distance is not None:
            metrics["contact"] = zero
        return EnvState(data, obs, zero, zero, metrics, info)

    def step_command(self, state: EnvState, torque: jax.Array) -> EnvState:
        """Step with joint torques in N·m (clamped to the motors' range by MuJoCo)."""
        data = state.pipeline_state.replace(ctrl=torque)
        data = jax.lax.fori_loop(0, self.n_substeps, lambda _, d: mjx.step(self.mjx_model, d), data)
        info = dict(state.info, t=state.info["t"] + 1)
        obs, e_p, e_r = self._observe(data, info)
        ep, er = jnp.linalg.norm(e_p), jnp.linalg.norm(e_r)
        success = ((ep < SUCCESS_POSITION) & (er < SUCCESS_ORIENTATION)).astype(ep.dtype)
        reward = -ep - 0.2 * er - 1e-3 * jnp.sum((torque / self.torque_max) ** 2) + success
        if self.precision_bonus:
            reward = reward + self.precision_bonus * (1.0 - jnp.tanh(ep / PRECISION_SCALE))
        out = finish_step(state, data, info, obs, reward, ep, er, success, self.episode_steps)
        return out.replace(metrics=dict(out.metrics, **self.violations(data, torque)))

    def violations(self, data: mjx.Data, torque: jax.Array) -> dict:
        """The step's hard-limit violations (``qpjax.envs.common``): ``saturation``,
        ``range_violation``, ``velocity_violation`` (with a velocity limit) and
        ``contact`` (among obstacles), each 1.0 or 0.0."""
        q, dtype = data.qpos, torque.dtype
        beyond = (q < self.q_low - POSITION_TOLERANCE) | (q > self.q_high + POSITION_TOLERANCE)
        out = {
            "saturation": saturated(torque, *self.torque_range.astype(dtype)),
            "range_violation": jnp.any(beyond & self.limited).astype(dtype),
        }
        if self.velocity_limit is not None:
            fast = jnp.abs(data.qvel) > self.velocity_limit * (1.0 + VELOCITY_TOLERANCE)
            out["velocity_violation"] = jnp.any(fast).astype(dtype)
        if self._least_distance is not None:
            out["contact"] = (self._least_distance(data.geom_xpos, data.geom_xmat) < 0).astype(dtype)
        return out

    def errors(self, data: mjx.Data, info: dict):
        """``(e_p, e_r)``: position error ``p* − p`` and orientation error ``log(R* Rᵀ)``
        (world; ``e_r = 0`` for a position reach)."""
        p, R = self.tcp_pose(data)
        if not self.orientation:
            return info["target_position"] - p, jnp.zeros(3, p.dtype)
        R_target = rotation.quaternion_to_matrix(info["target_orientation"])
        return info["target_position"] - p, rotation.log(R_target @ R.T)

    def _observe(self, data, info):
        p, R = self.tcp_pose(data)
        e_p, e_r = self.errors(data, info)
        remaining = 1.0 - info["t"].astype(p.dtype) / self.episode_steps
        pose = [p, R[:, 0], R[:, 1], e_p, e_r] if self.orientation else [p, e_p]
        obs = jnp.concatenate([data.qpos, data.qvel, *pose, remaining[None]])
        return obs, e_p, e_r

    def _clip_q(self, q):
        margin = 0.05
        return jnp.clip(q, self.q_low + margin, self.q_high - margin)
