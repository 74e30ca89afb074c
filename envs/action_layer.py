"""The QP action layer: the policy acts in task space, a qpjax controller turns
that into joint torques or thrusts inside the jitted step.

A *layer* is static structure (a built controller and how an action maps to its
params) plus one pure function, :meth:`command`: ``(state, action) ->
(env command, controller command)``. :class:`TaskSpaceEnv` composes a layer
with a core env into a new core env (same ``reset``/``step`` interface, for
brax's trainer and :mod:`qpjax.envs.gym`). The controller's status goes to
``metrics["qp_solved"]`` (1 when every level was solved) and
``info["qp_status"]``; when the QP fails the controller's safe fallback is
applied (arm: zero joint velocity with gravity compensation; AUV: zero thrust).

* :class:`ArmTwistLayer` — action ``a ∈ [-1, 1]^(6+k)``: the tool site's twist
  ``[v; ω] = [0.5 m/s · a₀:₃; 1.5 rad/s · a₃:₆]`` (world frame; a position-reach
  env such as ``ArmReach("arm3")`` takes ``v`` only, ``a ∈ [-1, 1]^(3+k)``) at level 0, a
  posture at level 1, hard joint position (over the env's physics substeps,
  :class:`qpjax.constraints.JointPositionConstraint`, and braking in time,
  :class:`qpjax.constraints.JointBrakingConstraint`), velocity and torque limits (the
  velocity limits at ``velocity_margin`` = 98 % of the model's: the QP plans the
  next velocity from the step's start, and over the 5 physics substeps in which the
  mass matrix and bias forces change the arm overshot it by up to 1.1 %) (and
  with an env's obstacles, :attr:`ArmReach.obstacle_pairs`, collision
  avoidance, margin 1 cm); the
  last ``k`` entries (optional) are log-weights of named tasks,
  ``w = w₀ · exp(2 a)``.
* :class:`AUVVelocityLayer` — action ``a ∈ [-1, 1]⁴``: level 0 keeps the
  vehicle level (roll, pitch → 0), level 1 takes the body twist on surge, sway,
  heave and yaw ``[0.5 m/s ×3; 0.5 rad/s] · a`` (hull frame), level 2 least
  thrust; thrust limits; the twist is tracked with the time constant
  ``time_constant`` (wrench ``(M / τ)(ν* − ν)``). ``mode="wrench"``: the body wrench ``[40 N ×3; 10 N·m] · a``
  on those axes instead. A velocity layer over all six axes would hold any
  roll or pitch it is given, cancelling the hull's own righting moment.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import mujoco
import numpy as np

import qpjax
from qpjax import constraints, tasks
from qpjax.envs.arm_reach import ArmReach
from qpjax.envs.auv_station_keeping import AUVStationKeeping
from qpjax.envs.common import TaskEnv
from qpjax.envs.state import EnvState
from qpjax.errors import ArgumentTypeError, ConfigurationError


def braking_deceleration(model: mujoco.MjModel, share: float) -> np.ndarray:
    """``share · (τ_max − |g|) / M_ii`` per joint at the model's home keyframe
    (its first; ``qpos0`` without one): a deceleration the torque limits ``τ_max``
    leave after the gravity torque ``g`` (at least a tenth of ``τ_max``), on the
    joint's own inertia ``M_ii``. The share is the margin for configurations
    where ``M_ii`` or ``g`` is larger and for the coupling the diagonal ignores."""
    d = mujoco.MjData(model)
    d.qpos[:] = model.key_qpos[0] if model.nkey else model.qpos0
    mujoco.mj_forward(model, d)
    inertia = np.zeros((model.nv, model.nv))
    mujoco.mj_fullM(model, d, inertia)
    tau = np.abs(model.actuator_ctrlrange[:, 1] * model.actuator_gear[:, 0])
    dofs = model.jnt_dofadr[model.actuator_trnid[:, 0]]  # every actuator drives one hinge (ArmReach's models)
    room = np.maximum(tau - np.abs(d.qfrc_bias[dofs]), 0.1 * tau)
    return share * room / np.diag(inertia)[dofs]


class ArmTwistLayer:
    """TCP twist actions for :class:`qpjax.envs.ArmReach` (module docstring).

    Args:
        env: the ArmReach env (its model and control period are used).
        max_linear, max_angular: twist per unit action (m/s, rad/s).
        log_weights: names of tasks whose weight the policy modulates
            (``"posture"``, ``"damping"``); each adds one action entry.
        iterations: interior-point iterations per level.
        velocity_margin: the fraction of the model's joint velocity limits the
            QP keeps to (module docstring).
        braking: the share of the torque limits' deceleration the braking bound
            counts on (:func:`braking_deceleration`).
    """

    def __init__(
        self,
        env: ArmReach,
        max_linear: float = 0.5,
        max_angular: float = 1.5,
        log_weights: tuple[str, ...] = (),
        iterations: int = 20,
        velocity_margin: float = 0.98,
        braking: float = 0.25,
    ):
        if not 0.0 < velocity_margin <= 1.0:
            raise ConfigurationError(f"velocity_margin must be in (0, 1], got {velocity_margin}")
        if not 0.0 < braking <= 1.0:
            raise ConfigurationError(f"braking must be in (0, 1], got {braking}")
        ctrl = qpjax.KinematicTreeController(
            env.model,
            dt=env.control_dt,
            force_output=True,
            include_bias_force_in_command=True,
            options=qpjax.SolverOptions(iterations=iterations),
        )
        ctrl.add_task("twist", tasks.BodyVelocityTask(env.site_name), priority=0)
        ctrl.add_task("posture", tasks.JointPositionTask(), priority=1, weight=0.1)
        ctrl.add_task("damping", tasks.JointVelocityTask(), priority=1, weight=0.01)
        # the torque is held over the env's physics substeps: bound the travel they make
        ctrl.add_constraint("position", constraints.JointPositionConstraint(substeps=env.n_substeps))
        ctrl.add_constraint("velocity", constraints.JointVelocityConstraint())
        ctrl.add_constraint("torque", constraints.JointForceConstraint())
        ctrl.add_constraint(
            "braking",
            constraints.JointBrakingConstraint(
                max_deceleration=braking_deceleration(env.model, braking), substeps=env.n_substeps
            ),
        )
        if env.obstacle_pairs is not None:
            ctrl.add_constraint("collision", constraints.CollisionAvoidanceConstraint(env.obstacle_pairs))
        self.controller = ctrl.build()
        unknown = [n for n in log_weights if n not in ("posture", "damping")]
        if unknown:
            raise ConfigurationError(
                f"log_weights: unknown tasks {unknown}; the layer's level-1 tasks are posture, damping"
            )
        self.log_weights = tuple(log_weights)
        self.n_twist = 6 if env.orientation else 3  # a position reach commands the linear velocity only
        self.scale = np.array([max_linear] * 3 + [max_angular] * 3)[: self.n_twist]
        params = self.controller.init_params()
        params["twist"] = params["twist"]._replace(selection=np.array([1.0] * 3 + [float(env.orientation)] * 3))
        params["posture"] = params["posture"]._replace(target=np.asarray(env.model.key_qpos[0]))
        params["velocity"] = params["velocity"]._replace(maximum=params["velocity"].maximum * velocity_margin)
        self.params = params

    @property
    def action_size(self) -> int:
        return self.n_twist + len(self.log_weights)

    def command(self, state: EnvState, action: jax.Array):
        """``(τ, cmd)``: the joint torques (bias included) and the controller's command."""
        a = jnp.clip(action, -1.0, 1.0)
        n = self.n_twist
        p = dict(self.params)
        p["twist"] = p["twist"]._replace(
            target=jnp.zeros(6, a.dtype).at[:n].set(a[:n] * jnp.asarray(self.scale, a.dtype))
        )
        for i, name in enumerate(self.log_weights):
            p[name] = p[name]._replace(weight=p[name].weight * jnp.exp(2.0 * a[n + i]))
        cmd = self.controller.solve(p, state.pipeline_state)
        return cmd.joint_force, cmd


class AUVVelocityLayer:
    """Surge, sway, heave and yaw actions for :class:`qpjax.envs.AUVStationKeeping` over
    a level that keeps the vehicle level (module docstring).

    Level 0: roll and pitch to zero (``BodyPoseTask`` of the hull, orientation
    target the current heading, selection roll and pitch; the default PD gains).
    Level 1: the policy's body twist ``[u, v, w, r]`` (``mode="velocity"``) or
    body wrench ``[X, Y, Z, N]`` (``mode="wrench"``) on surge, sway, heave, yaw.
    Level 2: least thrust. Thrust limits hold on every level.
    """

    AXES = np.array([0, 1, 2, 5])  # surge, sway, heave, yaw

    def __init__(
        self,
        env: AUVStationKeeping,
        mode: str = "velocity",
        max_linear: float = 0.5,
        max_angular: float = 0.5,
        max_force: float = 40.0,
        max_torque: float = 10.0,
        time_constant: float = 0.5,
        iterations: int = 20,
    ):
        if mode not in ("velocity", "wrench"):
            raise ConfigurationError(f"mode must be 'velocity' or 'wrench', got {mode!r}")
        ctrl = qpjax.AUVController(
            env.model, vehicle="hull", dt=env.control_dt, options=qpjax.SolverOptions(iterations=iterations)
        )
        ctrl.add_task("level", tasks.VehiclePoseTask("hull"), priority=0)
        task = (
            tasks.VehicleVelocityTask("hull", reference="hull")
            if mode == "velocity"
            else tasks.VehicleForceTask("hull", reference="hull")
        )
        ctrl.add_task("motion", task, priority=1)
        ctrl.add_task("least", tasks.LeastThrustTask(), priority=2, weight=1e-3)
        ctrl.add_constraint("limits", constraints.ThrustLimitConstraint())
        self.controller = ctrl.build()
        self.mode = mode
        self.scale = (
            np.array([max_linear] * 3 + [max_angular])
            if mode == "velocity"
            else np.array([max_force] * 3 + [max_torque])
        )
        p = self.controller.init_params()
        p["level"] = p["level"]._replace(selection=np.array([0, 0, 0, 1, 1, 0.0]))
        p["motion"] = p["motion"]._replace(selection=np.array([1, 1, 1, 0, 0, 1.0]))
        if mode == "velocity":  # the task's default damping 2 M tracks a twist with a 0.5 s time constant
            if not time_constant > 0:
                raise ConfigurationError(f"time_constant must be > 0 s, got {time_constant}")
            p["motion"] = p["motion"]._replace(damping=p["motion"].damping * (0.5 / time_constant))
        self.params = p
        self.body = env.body

    @property
    def action_size(self) -> int:
        return 4

    def command(self, state: EnvState, action: jax.Array):
        """``(f, cmd)``: the thrusts in newtons and the controller's command."""
        data = state.pipeline_state
        R = data.xmat[self.body].reshape(3, 3)
        yaw = jnp.arctan2(R[1, 0], R[0, 0])
        heading = jnp.stack([jnp.cos(yaw / 2), 0.0 * yaw, 0.0 * yaw, jnp.sin(yaw / 2)])
        target = jnp.zeros(6, R.dtype).at[self.AXES].set(jnp.clip(action, -1.0, 1.0) * self.scale)
        p = dict(self.params)
        p["level"] = p["level"]._replace(position_target=data.xpos[self.body], orientation_target=heading)
        p["motion"] = p["motion"]._replace(target=target)
        cmd = self.controller.solve(p, data)
        return cmd.thrust, cmd


class TaskSpaceEnv:
    """A core env whose actions go through a QP action layer.

    ``TaskSpaceEnv(ArmReach(), ArmTwistLayer)`` (a layer class, built on the env,
    with ``layer_kwargs``) or ``TaskSpaceEnv(env, layer)`` (a built layer).
    """

    backend = "mjx"

    def __init__(self, env, layer, **layer_kwargs):
        self.env = env
        if not isinstance(env, TaskEnv):
            raise ArgumentTypeError(
                "TaskSpaceEnv takes a task env (qpjax.envs.ArmReach, qpjax.envs.AUVStationKeeping), "
                f"got {type(env).__name__}"
            )
        self.layer = layer(env, **layer_kwargs) if isinstance(layer, type) else layer

    @property
    def action_size(self) -> int:
        return self.layer.action_size

    @property
    def observation_size(self) -> int:
        return self.env.observation_size

    @property
    def unwrapped(self):
        return self

    @property
    def task_env(self) -> TaskEnv:
        """The task env under the layer (its episode length, control period, model)."""
        return self.env

    @property
    def model(self):
        return self.env.model

    def reset(self, rng: jax.Array) -> EnvState:
        s = self.env.reset(rng)
        dtype = s.reward.dtype
        metrics = dict(s.metrics, qp_solved=jnp.ones((), dtype))
        info = dict(s.info, qp_status=jnp.asarray(qpjax.Status.SOLUTION_FOUND, jnp.int32))
        return s.replace(metrics=metrics, info=info)

    def step(self, state: EnvState, action: jax.Array) -> EnvState:
        command, cmd = self.layer.command(state, action)
        s = self.env.step_command(state, command)
        solved = (cmd.status == qpjax.Status.SOLUTION_FOUND).astype(s.reward.dtype)
        return s.replace(
            metrics=dict(s.metrics, qp_solved=solved), info=dict(s.info, qp_status=cmd.status.astype(jnp.int32))
        )
