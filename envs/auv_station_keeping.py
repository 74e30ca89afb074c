"""AUVStationKeeping: the shipped 8-thruster ROV reaches and holds a pose in a current.

Pure JAX core in brax / MuJoCo Playground form, like :mod:`qpjax.envs.arm_reach`.

* **Action** ``a ∈ [-1, 1]⁸``: thrusts ``f = 50 a`` N (clamped by MuJoCo to each
  thruster's range, −40 … 50 N), held for ``control_dt`` = 20 ms (2 physics steps).
* **Target**: a pose ``U(-r, r)`` m from the start in each axis (``target_range``
  r = 0.5 m), yaw ``U(-ψ, ψ)`` (``yaw_range`` ψ = π/4), level (zero roll and
  pitch). **Current**: a horizontal water velocity of
  ``U(0, max_current)`` m/s in a random direction, constant over the episode
  (MuJoCo's medium velocity ``opt.wind``, which the inertia-box drag sees).
* **Observation** (24): position error and orientation error ``log(R* Rᵀ)`` in the
  body frame (3 + 3), gravity direction in the body frame (3), body linear and
  angular velocity (3 + 3), the last thrusts / 50 N (8), the remaining episode
  fraction (1). The current is
  not observed: the policy must infer it from the motion.
* **Reward** per step: ``−‖e_p‖ − 0.5 ‖e_r‖ − 0.05 ‖ν‖ − 0.001 ‖a‖² + 1[success]``.
* **Violations** (``qpjax.envs.common``): ``metrics["saturation"]`` is 1.0 on a
  step whose thrust was clipped to a thruster's range (−40 N to 50 N: a raw
  action below −0.8 is).
* **Success**: ``‖e_p‖ < 0.1 m`` and ``‖e_r‖ < 0.1 rad``; ``metrics["success"]`` is
  the success at the last step (as in ArmReach), ``metrics["success_now"]`` the running one.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
from mujoco import mjx

from qpjax import kinematics, models, rotation
from qpjax.envs.common import TaskEnv, control_steps, finish_step, saturated
from qpjax.envs.state import EnvState

SUCCESS_POSITION = 0.1  # m
SUCCESS_ORIENTATION = 0.1  # rad
THRUST_SCALE = 50.0  # N per unit action


class AUVStationKeeping(TaskEnv):
    """Station keeping of the 8-thruster ROV with thrust actions.

    Args:
        control_dt: control period (s); a multiple of the model's 10 ms step.
        episode_seconds: episode length (s).
        max_current: largest current speed (m/s).
        target_range: half-width of the target position box (m).
        yaw_range: half-width of the target yaw interval (rad).
    """

    action_scale = THRUST_SCALE

    def __init__(
        self,
        control_dt: float = 0.02,
        episode_seconds: float = 5.0,
        max_current: float = 0.3,
        target_range: float = 0.5,
        yaw_range: float = float(np.pi / 4),
    ):
        self.model = models.load("rov8")
        self.mjx_model = kinematics.put_model(self.model)
        self.n_substeps, self.episode_steps = control_steps(self.model, control_dt, episode_seconds)
        self.control_dt = float(control_dt)
        self.max_current = float(max_current)
        self.target_range, self.yaw_range = float(target_range), float(yaw_range)
        self.body = mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_BODY, "hull")
        self.thrust_range = jnp.asarray(self.model.actuator_ctrlrange.T)  # (2, nu): low, high

    @property
    def observation_size(self) -> int:
        return 24

    def physics_model(self, current: jax.Array) -> mjx.Model:
        """The MJX model with this episode's current as the medium velocity."""
        return self.mjx_model.replace(opt=self.mjx_model.opt.replace(wind=current))

    def reset(self, rng: jax.Array) -> EnvState:
        k_pos, k_yaw, k_speed, k_dir = jax.random.split(rng, 4)
        dtype = jnp.zeros(()).dtype
        position = jax.random.uniform(k_pos, (3,), dtype, -1.0, 1.0) * self.target_range
        yaw = jax.random.uniform(k_yaw, (), dtype, -1.0, 1.0) * self.yaw_range
        quat = jnp.stack([jnp.cos(yaw / 2), 0.0 * yaw, 0.0 * yaw, jnp.sin(yaw / 2)])
        speed = jax.random.uniform(k_speed, (), dtype, 0.0, self.max_current)
        heading = jax.random.uniform(k_dir, (), dtype, -jnp.pi, jnp.pi)
        current = speed * jnp.stack([jnp.cos(heading), jnp.sin(heading), 0.0 * heading])
        # kinematics only: the observation needs the pose, and mjx.step recomputes the rest
        data = mjx.kinematics(self.mjx_model, kinematics.blank_data(self.mjx_model))
        info = {
            "target_position": position,
            "target_orientation": quat,
            "current": current,
            "t": jnp.zeros((), jnp.int32),
        }
        zero = jnp.zeros((), dtype)
        obs, e_p, e_r = self._observe(data, info, jnp.zeros(self.model.nu, dtype))
        metrics = {
            "position_error": jnp.linalg.norm(e_p),
            "orientation_error": jnp.linalg.norm(e_r),
            "success": zero,
            "success_now": zero,
            "saturation": zero,
        }
        return EnvState(data, obs, zero, zero, metrics, info)

    def step_command(self, state: EnvState, thrust: jax.Array) -> EnvState:
        """Step with thrusts in newtons (clamped to each thruster's range by MuJoCo)."""
        model = self.physics_model(state.info["current"])
        data = state.pipeline_state.replace(ctrl=thrust)
        data = jax.lax.fori_loop(0, self.n_substeps, lambda _, d: mjx.step(model, d), data)
        info = dict(state.info, t=state.info["t"] + 1)
        obs, e_p, e_r = self._observe(data, info, thrust)
        ep, er = jnp.linalg.norm(e_p), jnp.linalg.norm(e_r)
        success = ((ep < SUCCESS_POSITION) & (er < SUCCESS_ORIENTATION)).astype(ep.dtype)
        reward = (
            -ep - 0.5 * er - 0.05 * jnp.linalg.norm(data.qvel) - 1e-3 * jnp.sum((thrust / THRUST_SCALE) ** 2) + success
        )
        out = finish_step(state, data, info, obs, reward, ep, er, success, self.episode_steps)
        # the hard-limit violation a vehicle has (qpjax.envs.common): a thrust beyond its range
        saturation = saturated(thrust, *self.thrust_range.astype(thrust.dtype))
        return out.replace(metrics=dict(out.metrics, saturation=saturation))

    def pose(self, data: mjx.Data):
        return data.xpos[self.body], data.xmat[self.body].reshape(3, 3)

    def errors(self, data: mjx.Data, info: dict):
        """``(e_p, e_r)`` in the body frame: ``Rᵀ (p* − p)`` and ``Rᵀ log(R* Rᵀ)``."""
        p, R = self.pose(data)
        R_target = rotation.quaternion_to_matrix(info["target_orientation"])
        return R.T @ (info["target_position"] - p), R.T @ rotation.log(R_target @ R.T)

    def _observe(self, data, info, thrust):
        p, R = self.pose(data)
        e_p, e_r = self.errors(data, info)
        gravity = R.T @ jnp.array([0.0, 0.0, -1.0], p.dtype)
        # free joint: qvel = [world linear velocity; body angular velocity]
        v_body, w_body = R.T @ data.qvel[:3], data.qvel[3:6]
        remaining = 1.0 - info["t"].astype(p.dtype) / self.episode_steps
        obs = jnp.concatenate([e_p, e_r, gravity, v_body, w_body, thrust / THRUST_SCALE, remaining[None]])
        return obs, e_p, e_r
