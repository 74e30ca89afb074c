"""The AUV controller (docs/design.md §4): thruster allocation for any number of fixed
or moving thrusters, as a strict hierarchy.

Variable ``joint_force`` ``f``: one command per thruster (the actuator's
``ctrl``; with a unit gear, the thrust in newtons), sent as ``cmd.thrust``. The actuation matrix is
recomputed from the current MJX kinematics at every solve, so thrusters on
moving parts (azimuth pods on hinges) need nothing special. With
:attr:`Status.NO_SOLUTION` the command is zero thrust.

    ctrl = qpjax.AUVController(model, vehicle="hull", thrusters=None, dt=0.02)   # None: every site actuator
    ctrl.add_task("wrench", qpjax.tasks.VehicleForceTask("hull"), priority=0)
    ctrl.add_constraint("limits", qpjax.constraints.ThrustLimitConstraint())
    controller = ctrl.build()
    cmd = controller.solve(controller.init_params(), data)   # cmd.thrust (nt,)

Its tasks are the vehicle tasks (``qpjax.tasks.vehicle``): ``VehicleForceTask``
(``‖S (F* − B_ref f)‖²``), ``VehicleVelocityTask`` (through a gain to a wrench),
``VehiclePoseTask`` (through a PD to a wrench), ``LeastThrustTask``. The arm's
``Body*`` tasks are refused with their counterpart named: they are velocity or
force tasks of a kinematic tree, with other params and other units.
"""

from __future__ import annotations

import warnings
from collections.abc import Sequence
from typing import NamedTuple

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
from mujoco import mjx

from qpjax import kinematics
from qpjax.context import VehicleContext, VehicleState
from qpjax.controllers.base import BuiltController, ControllerBase, LoweredHierarchy, lower, used_variables
from qpjax.errors import ArgumentTypeError, ConfigurationError
from qpjax.solver.hierarchy import solve_hierarchy
from qpjax.solver.linalg import full_precision
from qpjax.solver.options import SolverOptions
from qpjax.tasks.base import Task
from qpjax.tasks.body import BodyForceTask, BodyPoseTask, BodyVelocityTask
from qpjax.variables import JOINT_FORCE, Variables


class AUVCommand(NamedTuple):
    """Per vehicle (leading batch axes under vmap). ``task_error``: what each level
    achieved, the residual norm of its rows in their own units (a wrench task:
    the wrench it could not give, N and N·m). ``uncertified``: no level is
    certified (``NO_SOLUTION``) and the thrusts are level 0's iterate, within
    every limit; False with zero thrust."""

    thrust: jax.Array  # (nt,) thruster commands (the actuators' ctrl)
    status: jax.Array
    num_levels_solved: jax.Array
    level_solved: jax.Array
    task_error: jax.Array  # (L,)
    uncertified: jax.Array  # bool

    @property
    def joint_force(self) -> jax.Array:
        """Deprecated name of :attr:`thrust`."""
        warnings.warn("AUVCommand.joint_force is now AUVCommand.thrust", DeprecationWarning, stacklevel=2)
        return self.thrust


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
        thrusters: Sequence[str] | None = None,
        dt: float = 0.02,
        options: SolverOptions = SolverOptions(),
    ) -> None:
        if not isinstance(model, mujoco.MjModel):
            raise ArgumentTypeError(f"model must be a mujoco.MjModel, got {type(model).__name__}")
        if not (isinstance(dt, (int, float)) and dt > 0):
            raise ConfigurationError(f"dt must be a positive number of seconds, got {dt!r}")
        th = kinematics.vehicle_thrusters(model, vehicle, thrusters)
        ctx = VehicleContext(model, float(dt), th.body, th.dof, th.names, th.actuators, th.sites, th.gears, {})
        ctx.frame_index("world")
        ctx.frame_index(vehicle)
        super().__init__(ctx, options)
        self.vehicle = vehicle

    def add_task(self, name: str, task: Task, priority: int = 0, weight: float = 1.0) -> AUVController:
        """As :meth:`ControllerBase.add_task`. The AUV's tasks are wrenches made by
        thrusters (:mod:`qpjax.tasks.vehicle`); an arm's body task (a velocity or
        force task of a kinematic tree) is refused with its vehicle counterpart named."""
        counterpart = {
            BodyForceTask: "VehicleForceTask",
            BodyVelocityTask: "VehicleVelocityTask",
            BodyPoseTask: "VehiclePoseTask",
        }.get(type(task))
        if counterpart is not None:
            raise ConfigurationError(
                f"task {name!r}: {type(task).__name__} is a kinematic-tree task; the AUV controller takes "
                f"tasks.{counterpart}({task.frame!r}, reference={task.reference!r}) (a wrench from the thrusters)"
            )
        return super().add_task(name, task, priority, weight)

    def build(self) -> BuiltAUVController:
        """The controller (:class:`BuiltAUVController`); the builder is closed."""
        self._close()
        return BuiltAUVController(self, Variables(used_variables(self.spec, (JOINT_FORCE,)), self.ctx.nt))


class BuiltAUVController(BuiltController):
    """The built allocation: :meth:`init_params`, :meth:`make_data`, the pure
    :meth:`solve` and :meth:`apply` (the command into ``data.ctrl``)."""

    def __init__(self, builder: AUVController, variables: Variables):
        super().__init__(builder, variables)
        self.thrusters = self.ctx.thrusters

    def kinematics(self, data: mjx.Data) -> kinematics.VehicleKinematics:
        c = self.ctx
        return kinematics.compute_vehicle(
            self.mjx_model, data, self.frames, c.body, c.dof, c.sites, c.actuators, c.gears
        )

    def _lower(self, params: dict, data: mjx.Data):
        params, data, valid, state_ok = self._safe_inputs(params, data)
        kin = self.kinematics(data)
        state = VehicleState(kin, self.ctx.dt)
        valid = {name: ok & state_ok for name, ok in valid.items()}
        return kin, lower(self.spec, self.variables, params, state, valid=valid), params, state, state_ok

    @full_precision
    def hierarchy(self, params: dict, data: mjx.Data) -> LoweredHierarchy:
        """The hierarchy that :meth:`solve` hands to :func:`qpjax.solve_hierarchy`
        at this state (variable: the thrust commands)."""
        return self._lower(params, data)[1]

    @full_precision
    def solve(self, params: dict, data: mjx.Data) -> AUVCommand:
        """One allocation for one vehicle; pure (jit, vmap and grad it)."""
        kin, h, params, state, state_ok = self._lower(params, data)
        sol = solve_hierarchy(
            h.levels,
            h.inequalities,
            h.equalities,
            options=self.options,
            fallback=jnp.zeros((self.variables.n,), kin.B.dtype),
        )
        lim = self._limited(params, state, state_ok, h.levels, sol)
        f = self.variables.get(lim.x, JOINT_FORCE)
        f = jnp.where(lim.sent & jnp.isfinite(f), f, 0.0)
        return AUVCommand(f, lim.status, lim.num_levels_solved, lim.level_solved, lim.task_error, lim.uncertified)

    def apply(self, data: mjx.Data, cmd: AUVCommand) -> mjx.Data:
        """``data`` with the thrusters' ``ctrl`` set to the command."""
        return data.replace(ctrl=data.ctrl.at[np.asarray(self.ctx.actuators)].set(cmd.thrust))
