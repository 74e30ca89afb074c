"""The kinematic-tree controller (docs/design.md §3): serial arms and other trees.

Variables ``joint_velocity`` ``v`` (the velocity command for the next period)
and ``joint_force`` ``τ`` (bias excluded), each over the controlled joints and
present only if a task or constraint uses it. With both, dynamics consistency
``τ = M (v − q̇)/dt`` holds on every level; with ``τ``, force limits
``τ_min ≤ τ + b ≤ τ_max`` are added (``"joint_force_limits"``) unless a
:class:`~qpjax.constraints.JointForceConstraint` is given. Outputs:

* ``joint_velocity``: ``v``, or ``q̇ + dt M⁻¹ τ`` without ``v``;
* ``joint_force``: ``τ`` (+ ``b`` with ``include_bias_force_in_command``), or
  ``M (v − q̇)/dt`` (+ ``b``) without ``τ``.

With :attr:`Status.NO_SOLUTION` the command is level 0's uncertified iterate
where it meets every constraint row and limit (``uncertified``), else the safe
fallback: zero joint velocity, and zero joint force (bias compensation only,
when it is included). A level's answer beyond a joint velocity or force limit
by more than 1e-3 of the limit (float32) does not count as solved: the
command is then the deepest level's answer within the limits
(``PARTIAL_SOLUTION_FOUND``), never a ``SOLUTION_FOUND`` beyond one.

    ctrl = qpjax.KinematicTreeController(model, dt=0.01)
    ctrl.add_task("reach", qpjax.tasks.BodyPoseTask("hand"), priority=0)
    ctrl.add_task("posture", qpjax.tasks.JointPositionTask(), priority=1)
    ctrl.add_constraint("vel", qpjax.constraints.JointVelocityConstraint())
    controller = ctrl.build()
    params = controller.init_params()
    cmd = controller.solve(params, data)          # data: mjx.Data
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import NamedTuple

import jax
import jax.numpy as jnp
import mujoco
from mujoco import mjx

from qpjax import kinematics
from qpjax.constraints.joint import JointForceConstraint
from qpjax.context import BuildContext, State
from qpjax.controllers.base import BuiltController, ControllerBase, LoweredHierarchy, lower, used_variables
from qpjax.errors import ArgumentTypeError, ConfigurationError
from qpjax.solver import linalg
from qpjax.solver.hierarchy import solve_hierarchy
from qpjax.solver.linalg import full_precision
from qpjax.solver.options import SolverOptions
from qpjax.solver.terms import Equality
from qpjax.variables import JOINT_FORCE, JOINT_VELOCITY, ORDER, Variables


class KinematicTreeCommand(NamedTuple):
    """Per robot (leading batch axes under vmap). An output that is off is None.

    ``task_error``: what each level achieved, the residual norm of its rows in
    their own units (:attr:`qpjax.HierarchySolution.task_error`). ``uncertified``:
    no level is certified (``NO_SOLUTION``), and the command is level 0's
    iterate, which meets every constraint row and every limit; False with the
    fallback (zero velocity, bias compensation only)."""

    joint_velocity: jax.Array | None  # (nc,)
    joint_force: jax.Array | None  # (nc,)
    status: jax.Array  # int32 qpjax.Status
    num_levels_solved: jax.Array  # int32
    level_solved: jax.Array  # (L,) bool
    task_error: jax.Array  # (L,)
    uncertified: jax.Array  # bool


class KinematicTreeController(ControllerBase):
    """Builder of a kinematic-tree controller. Static from :meth:`build` on.

    Args:
        model: ``mujoco.MjModel``.
        dt: control period in seconds (the time ``v`` is held).
        joints: names of the controlled hinge/slide joints (None: all of them).
        velocity_output, force_output: which commands to return.
        include_bias_force_in_command: add ``b = qfrc_bias`` to the force
            command (off for robots that compensate it themselves, e.g. a Panda).
        options: :class:`qpjax.SolverOptions`.
    """

    allowed_variables = ORDER

    def __init__(
        self,
        model: mujoco.MjModel,
        dt: float,
        joints: Sequence[str] | None = None,
        velocity_output: bool = True,
        force_output: bool = False,
        include_bias_force_in_command: bool = True,
        options: SolverOptions = SolverOptions(),
    ) -> None:
        if not isinstance(model, mujoco.MjModel):
            raise ArgumentTypeError(f"model must be a mujoco.MjModel, got {type(model).__name__}")
        if not (isinstance(dt, (int, float)) and dt > 0):
            raise ConfigurationError(f"dt must be a positive number of seconds, got {dt!r}")
        if not (velocity_output or force_output):
            raise ConfigurationError("at least one of velocity_output and force_output must be on")
        dofs, qpos_idx = kinematics.joint_dofs(model, joints)
        names = tuple(mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_JOINT, int(model.dof_jntid[d])) for d in dofs)
        ctx = BuildContext(model, float(dt), names, tuple(dofs), tuple(qpos_idx))
        ctx.frame_index("world")
        super().__init__(ctx, options)
        self.velocity_output, self.force_output = velocity_output, force_output
        self.include_bias = include_bias_force_in_command

    def _check_variable(self, who, var):
        super()._check_variable(who, var)
        if var == JOINT_FORCE:
            m = self.ctx.model
            actuated = {
                int(m.actuator_trnid[a, 0])
                for a in range(m.nu)
                if m.actuator_trntype[a] == int(mujoco.mjtTrn.mjTRN_JOINT)
            }
            missing = [j for j in self.ctx.joints if mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, j) not in actuated]
            if missing:
                raise ConfigurationError(
                    f"{who} needs joint_force, which is impossible here: joints {', '.join(missing)} have no actuator"
                )

    def build(self) -> BuiltKinematicTreeController:
        """The controller (:class:`BuiltKinematicTreeController`); the builder is closed."""
        self._check_open()
        names = used_variables(self.spec, ORDER)
        if JOINT_FORCE in names and not any(
            isinstance(c, JointForceConstraint) for c in self.spec.constraints.values()
        ):
            self.add_constraint("joint_force_limits", JointForceConstraint())
        self._close()
        # the QP solves for dt·τ (an impulse): v and dt·τ ~ M v are of one magnitude
        scales = tuple(1.0 / self.ctx.dt if v == JOINT_FORCE else 1.0 for v in names)
        return BuiltKinematicTreeController(self, Variables(names, self.ctx.nc, scales))


class BuiltKinematicTreeController(BuiltController):
    """The built controller: :meth:`init_params`, :meth:`make_data` and the pure :meth:`solve`."""

    def __init__(self, builder: KinematicTreeController, variables: Variables):
        super().__init__(builder, variables)
        self.velocity_output, self.force_output = builder.velocity_output, builder.force_output
        self.include_bias = builder.include_bias
        self.joints = self.ctx.joints
        self.need_dynamics = JOINT_FORCE in variables or self.force_output

    def kinematics(self, data: mjx.Data) -> kinematics.Kinematics:
        return kinematics.compute(
            self.mjx_model, data, self.frames, self.ctx.dofs, self.ctx.qpos_idx, self.need_dynamics
        )

    def _lower(self, params: dict, data: mjx.Data):
        params, data, valid, state_ok = self._safe_inputs(params, data)
        kin = self.kinematics(data)
        dtype = kin.q.dtype
        state = State(kin, self.ctx.dt)
        valid = {name: ok & state_ok for name, ok in valid.items()}
        var, dt = self.variables, self.ctx.dt
        equalities = ()
        if JOINT_VELOCITY in var and JOINT_FORCE in var:
            # τ − M v / dt = −M q̇ / dt
            C = var.assemble(
                {JOINT_VELOCITY: -kin.M / dt, JOINT_FORCE: jnp.eye(var.size, dtype=dtype)}, var.size, dtype
            )
            equalities = (Equality(C, -kin.M @ kin.qdot / dt),)
        return kin, lower(self.spec, var, params, state, equalities, valid), params, state, state_ok

    @full_precision
    def hierarchy(self, params: dict, data: mjx.Data) -> LoweredHierarchy:
        """The hierarchy that :meth:`solve` hands to :func:`qpjax.solve_hierarchy` at
        this state, over the stacked variables (:attr:`variables`): to inspect a
        controller or check it against another solver."""
        return self._lower(params, data)[1]

    @full_precision
    def solve(self, params: dict, data: mjx.Data) -> KinematicTreeCommand:
        """One control step for one robot; pure (jit, vmap and grad it)."""
        kin, h, params, state, state_ok = self._lower(params, data)
        var, dt = self.variables, self.ctx.dt
        sol = solve_hierarchy(
            h.levels, h.inequalities, h.equalities, options=self.options, fallback=jnp.zeros((var.n,), kin.q.dtype)
        )
        lim = self._limited(params, state, state_ok, h.levels, sol)
        ok = lim.sent
        v = var.get(lim.x, JOINT_VELOCITY) if JOINT_VELOCITY in var else None
        tau = var.get(lim.x, JOINT_FORCE) if JOINT_FORCE in var else None
        velocity = force = None
        if self.velocity_output:
            if v is None:
                # M is SPD: the unrolled Cholesky (no LAPACK call inside a batched loop)
                v = kin.qdot + dt * linalg.cho_solve(linalg.cholesky(kin.M), tau)
            velocity = jnp.where(ok & jnp.isfinite(v), v, 0.0)
        if self.force_output:
            if tau is None:
                tau = kin.M @ (v - kin.qdot) / dt
            tau = jnp.where(ok, tau, 0.0)
            # non-finite states (NaN qpos/qvel) give a non-finite bias: never in a command
            bias = jnp.where(jnp.isfinite(kin.bias), kin.bias, 0.0)
            force = tau + bias if self.include_bias else tau
            force = jnp.where(jnp.isfinite(force), force, 0.0)
        return KinematicTreeCommand(
            velocity, force, lim.status, lim.num_levels_solved, lim.level_solved, lim.task_error, lim.uncertified
        )
