"""The AUV controller (docs/design.md §4): thruster allocation for any number of fixed
or moving thrusters, as a strict hierarchy.

Variable ``joint_force`` ``f``: one command per thruster (the actuator's
``ctrl``; with a unit gear, the thrust in newtons). The actuation matrix is
recomputed from the current MJX kinematics at every solve, so thrusters on
moving parts (azimuth pods on hinges) need nothing special. With
:attr:`Status.NO_SOLUTION` the command is zero thrust.

    ctrl = qpjax.AUVController(model, vehicle="hull", thrusters=None, dt=0.02)   # None: every site actuator
    ctrl.add_task("wrench", qpjax.tasks.BodyForceTask("hull"), priority=0)
    ctrl.add_constraint("limits", qpjax.constraints.ThrustLimitConstraint())
    controller = ctrl.build()
    cmd = controller.solve(controller.init_params(), data)   # cmd.joint_force (nt,)

Body tasks of the vehicle are lowered to vehicle tasks (``qpjax.tasks.vehicle``):
``BodyForceTask`` → ``VehicleForceTask`` (``‖S (F* − B_ref f)‖²``),
``BodyVelocityTask`` → ``VehicleVelocityTask`` (through a gain to a wrench),
``BodyPoseTask`` → ``VehiclePoseTask`` (through a PD to a wrench).
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
from mujoco import mjx

from qpjax import kinematics
from qpjax.controllers.base import (
    ControllerBase,
    as_arrays,
    check_params,
    default_params,
    lower_and_solve,
    make_data,
    used_variables,
)
from qpjax.errors import ConfigurationError, ModelError
from qpjax.solver.linalg import full_precision
from qpjax.solver.options import SolverOptions
from qpjax.solver.status import Status
from qpjax.tasks.body import BodyForceTask, BodyPoseTask, BodyVelocityTask
from qpjax.tasks.vehicle import VehicleContext, VehicleForceTask, VehiclePoseTask, VehicleState, VehicleVelocityTask
from qpjax.variables import JOINT_FORCE, Variables


class AUVCommand(NamedTuple):
    joint_force: jax.Array  # (nt,) thruster commands
    status: jax.Array
    num_levels_solved: jax.Array
    level_solved: jax.Array


def _site_actuators(model):
    return [a for a in range(model.nu) if model.actuator_trntype[a] == int(mujoco.mjtTrn.mjTRN_SITE)]


class AUVController(ControllerBase):
    """Builder of an AUV thruster-allocation controller.

    Args:
        model: ``mujoco.MjModel``.
        vehicle: name of the vehicle body; it must have a free joint.
        thrusters: actuator names, each a site actuator (None: every site actuator).
        dt: control period (s), used by rate limits.
        options: :class:`qpjax.SolverOptions`.
    """

    allowed_variables = (JOINT_FORCE,)

    def __init__(
        self,
        model: mujoco.MjModel,
        vehicle: str,
        thrusters=None,
        dt: float = 0.02,
        options: SolverOptions = SolverOptions(),
    ):
        if not isinstance(model, mujoco.MjModel):
            raise TypeError(f"model must be a mujoco.MjModel, got {type(model).__name__}")
        if not (isinstance(dt, (int, float)) and dt > 0):
            raise ConfigurationError(f"dt must be a positive number of seconds, got {dt!r}")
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
        ctx = VehicleContext(model, float(dt), body, int(model.jnt_dofadr[jnt]), names, tuple(acts), sites, gears, {})
        ctx.frame("world")
        ctx.frame(vehicle)
        super().__init__(ctx, options)
        self.vehicle = vehicle

    def add_task(self, name, task, priority=0, weight=1.0):
        """As :meth:`ControllerBase.add_task`; body tasks of the vehicle are lowered to
        vehicle tasks (module docstring)."""
        lowered = {
            BodyForceTask: VehicleForceTask,
            BodyVelocityTask: VehicleVelocityTask,
            BodyPoseTask: VehiclePoseTask,
        }
        if type(task) in lowered:
            if getattr(task, "root", "world") != "world":
                raise ConfigurationError(f"task {name!r}: the AUV controller takes body tasks with root='world' only")
            task = lowered[type(task)](task.frame, task.reference)
        return super().add_task(name, task, priority, weight)

    def build(self) -> BuiltAUVController:
        self._check_open()
        if not self.spec.tasks:
            raise ConfigurationError("add at least one task before build()")
        self._built = True
        return BuiltAUVController(self, Variables(used_variables(self.spec, (JOINT_FORCE,)), self.ctx.nt))


class BuiltAUVController:
    def __init__(self, builder: AUVController, variables: Variables):
        self.ctx, self.spec, self.options, self.variables = builder.ctx, builder.spec, builder.options, variables
        self.model = builder.ctx.model
        self.mjx_model = mjx.put_model(kinematics.controller_model(self.model))
        self.frames = tuple(self.ctx.frames.values())
        self.thrusters = self.ctx.thrusters
        self._defaults = default_params(self.spec, self.ctx)

    def init_params(self, dtype=None) -> dict:
        return as_arrays(self._defaults, dtype)

    def make_data(self, qpos=None, qvel=None) -> mjx.Data:
        """An ``mjx.Data`` of this model with ``qpos``/``qvel`` set (defaults: ``qpos0``, 0)."""
        return make_data(self.mjx_model, qpos, qvel)

    def kinematics(self, data: mjx.Data) -> kinematics.VehicleKinematics:
        c = self.ctx
        return kinematics.compute_vehicle(
            self.mjx_model, data, self.frames, c.body, c.dof, c.sites, c.actuators, c.gears
        )

    @full_precision
    def solve(self, params: dict, data: mjx.Data) -> AUVCommand:
        """One allocation for one vehicle; pure (jit, vmap and grad it)."""
        check_params(self._defaults, params)
        kin = self.kinematics(data)
        params = jax.tree.map(lambda a: jnp.asarray(a, kin.B.dtype), params)
        sol = lower_and_solve(self.spec, self.variables, params, VehicleState(kin, self.ctx.dt), self.options)
        f = jnp.where(sol.status != Status.NO_SOLUTION, self.variables.get(sol.x, JOINT_FORCE), 0.0)
        return AUVCommand(f, sol.status, sol.num_levels_solved, sol.level_solved)

    def apply(self, data: mjx.Data, cmd: AUVCommand) -> mjx.Data:
        """``data`` with the thrusters' ``ctrl`` set to the command."""
        return data.replace(ctrl=data.ctrl.at[np.asarray(self.ctx.actuators)].set(cmd.joint_force))
