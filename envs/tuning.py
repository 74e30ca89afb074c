"""Differentiable gain tuning: the cost of an MJX rollout of a controlled arm as
a differentiable function of the controller's gains and weights (used by
``examples/tune_gains.py`` and its gradient test).

The TCP follows a circle under a 2-level controller: level 0 the TCP position
(``BodyPositionTask``: gain ``k`` and a feed-forward ``α · ṗ*``), level 1 a
posture (weight ``w``, gain ``k_q``); hard joint position, velocity and torque
limits. The torque command (bias included) drives MJX for the whole rollout::

    J(θ) = mean_t ‖p*(t) − p(t)‖² / (1 cm)² + 1e-4 · mean_t ‖τ(t) / τ_max‖²,
    θ = (log k, log w, log k_q, α)

``jax.grad`` of ``J`` goes through every QP of the hierarchy at every control
step and through the physics.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
from mujoco import mjx

import qpjax
from qpjax import constraints, models, tasks

SITES = {"panda": "tcp", "arm3": "tip"}


class Setup:
    """A controlled arm and the circle it tracks (static structure)."""

    def __init__(self, model_name="panda", seconds=1.0, control_dt=0.01, radius=0.05):
        self.model = models.load(model_name)
        site = SITES[model_name]
        self.substeps = int(round(control_dt / self.model.opt.timestep))
        ctrl = qpjax.KinematicTreeController(
            self.model, dt=control_dt, force_output=True, include_bias_force_in_command=True
        )
        ctrl.add_task("track", tasks.BodyPositionTask(site), priority=0)
        ctrl.add_task("posture", tasks.JointPositionTask(), priority=1)
        ctrl.add_constraint("position", constraints.JointPositionConstraint())
        ctrl.add_constraint("velocity", constraints.JointVelocityConstraint())
        ctrl.add_constraint("torque", constraints.JointForceConstraint())
        self.controller = ctrl.build()
        self.q0 = np.asarray(self.model.key_qpos[0])
        d = mujoco.MjData(self.model)
        d.qpos[:] = self.q0
        mujoco.mj_kinematics(self.model, d)
        sid = mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_SITE, site)
        self.centre = d.site_xpos[sid].copy()
        self.site = self.controller.frame_index(site)
        self.steps = int(round(seconds / control_dt))
        self.control_dt, self.radius = control_dt, radius
        self.omega = 2 * np.pi / seconds
        self.torque_max = np.asarray(self.model.actuator_ctrlrange[:, 1])

    def circle(self, t):
        """Target position and velocity at time ``t`` (circle in the y-z plane, starting at the centre's side)."""
        c, s = jnp.cos(self.omega * t), jnp.sin(self.omega * t)
        p = self.centre + self.radius * jnp.stack([0.0 * c, s, 1.0 - c])
        v = self.radius * self.omega * jnp.stack([0.0 * c, c, s])
        return p, v


def initial_theta():
    """``(log k, log w, log k_q, α)`` at the controller's defaults and no feed-forward."""
    return jnp.array([np.log(10.0), 0.0, np.log(10.0), 0.0])


def rollout_cost(theta, setup: Setup):
    """``J(θ)`` of the module docstring: one MJX rollout, differentiable in ``θ``."""
    ctl = setup.controller
    dtype = theta.dtype
    p0 = ctl.init_params(dtype)
    p0["posture"] = p0["posture"]._replace(target=jnp.asarray(setup.q0, dtype))
    data = ctl.make_data(setup.q0)
    data = jax.tree.map(lambda a: a.astype(dtype) if jnp.issubdtype(a.dtype, jnp.floating) else a, data)
    mm = ctl.mjx_model  # the controller's copy: no constraints, so reverse mode goes through mjx.step

    def control(d, k):
        t = (k + 1) * setup.control_dt
        target, velocity = setup.circle(t)
        p = dict(p0)
        p["track"] = p["track"]._replace(target=target, gain=jnp.exp(theta[0]), feedforward=theta[3] * velocity)
        p["posture"] = p["posture"]._replace(weight=jnp.exp(theta[1]), gain=jnp.exp(theta[2]))
        cmd = ctl.solve(p, d)
        d = d.replace(ctrl=cmd.joint_force)
        d = jax.lax.fori_loop(0, setup.substeps, lambda _, x: mjx.step(mm, x), d)
        err = target - ctl.kinematics(d).pos[setup.site]
        effort = jnp.sum((cmd.joint_force / setup.torque_max) ** 2)
        return d, (jnp.sum(err**2), effort)

    _, (err2, effort) = jax.lax.scan(control, data, jnp.arange(setup.steps))
    return jnp.mean(err2) / 0.01**2 + 1e-4 * jnp.mean(effort)
