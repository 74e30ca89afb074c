"""What every controller shares: registering tasks and constraints with their
priorities and weights (static), default params (traced), and lowering both to
one :func:`qpjax.solve_hierarchy` call.

A controller subclass decides the variables, the kinematics it computes from
``mjx.Data`` and the commands it returns; see ``kinematic_tree.py``, ``auv.py``.
"""

from __future__ import annotations

import copy
import warnings
from typing import NamedTuple

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
from mujoco import mjx

from qpjax import _startup, kinematics, rotation
from qpjax.constraints.base import Constraint
from qpjax.errors import ArgumentTypeError, ConfigurationError, ShapeError, UsageError
from qpjax.solver.hierarchy import level_task_errors, levels_by_priority
from qpjax.solver.options import SolverOptions
from qpjax.solver.status import Status
from qpjax.solver.terms import Inequality, LeastSquares
from qpjax.tasks.base import Task
from qpjax.variables import Variables


class TaskEntry(NamedTuple):
    task: Task
    priority: int  # 0 is the highest; a term's level is priority + its local_priority


class ControllerSpec:
    """The static part of a controller: tasks, constraints, variables, options."""

    def __init__(self):
        self.tasks: dict[str, TaskEntry] = {}
        self.constraints: dict[str, Constraint] = {}
        self.default_weights: dict[str, float] = {}

    def check_name(self, name: str):
        if not isinstance(name, str) or not name:
            raise ConfigurationError(f"a task or constraint name must be a non-empty str, got {name!r}")
        if name in self.tasks or name in self.constraints:
            raise ConfigurationError(f"duplicate name {name!r}: names of tasks and constraints must be unique")


def check_params(defaults: dict, params: dict):
    """Raise, at trace time, if ``params`` does not have the structure and shapes of
    ``defaults`` (scalars may be given per row where the default is a scalar)."""
    if set(params) != set(defaults):
        missing, extra = set(defaults) - set(params), set(params) - set(defaults)
        raise ConfigurationError(
            f"params keys differ from init_params(): missing {sorted(missing)}, unknown {sorted(extra)}"
        )
    for name, default in defaults.items():
        given = params[name]
        if type(given) is not type(default):
            raise ConfigurationError(f"params[{name!r}] must be a {type(default).__name__}, got {type(given).__name__}")
        for field, d_leaf, g_leaf in zip(default._fields, default, given):
            d_leaves, g_leaves = jax.tree.leaves(d_leaf), jax.tree.leaves(g_leaf)
            if len(d_leaves) != len(g_leaves):
                raise ShapeError(f"params[{name!r}].{field} has the wrong structure")
            for dl, gl in zip(d_leaves, g_leaves):
                ds, gs = np.shape(dl), np.shape(gl)
                if gs != ds and not (ds == () and len(gs) == 1):
                    raise ShapeError(f"params[{name!r}].{field} has shape {gs}; expected {ds}")


def _concrete(a) -> bool:
    return not isinstance(a, jax.core.Tracer)


def check_values(params: dict):
    """Raise for values that are no params, where they are known (not traced):
    ``active`` outside ``[0, 1]``, a negative weight, a quaternion target of norm
    below :data:`qpjax.rotation.MIN_QUATERNION_NORM`. Under ``jit``/``vmap`` the
    same values mark the element invalid (its level is not solved)."""
    for name, p in params.items():
        active = getattr(p, "active", None)
        if active is not None and _concrete(active) and np.any((np.asarray(active) < 0) | (np.asarray(active) > 1)):
            raise ConfigurationError(f"params[{name!r}].active must be in [0, 1] (0 off, 1 on), got {active}")
        weight = getattr(p, "weight", None)
        if weight is not None and _concrete(weight) and np.any(np.asarray(weight) < 0):
            raise ConfigurationError(f"params[{name!r}].weight must be >= 0, got {weight}")
        for field in getattr(type(p), "quaternion_fields", ()):
            q = getattr(p, field)
            if _concrete(q) and np.all(np.isfinite(q)) and np.sum(np.square(q)) <= rotation.MIN_QUATERNION_NORM**2:
                raise ConfigurationError(
                    f"params[{name!r}].{field} = {np.asarray(q)} is no rotation (norm below "
                    f"{rotation.MIN_QUATERNION_NORM}); pass a unit quaternion [w, x, y, z], e.g. [1, 0, 0, 0]"
                )


def check_data(model: mujoco.MjModel, data) -> None:
    """Raise unless ``data`` is an ``mjx.Data`` of ``model``'s sizes."""
    if isinstance(data, mujoco.MjData):
        raise ConfigurationError(
            "solve takes an mjx.Data, got a mujoco.MjData: pass controller.make_data(d.qpos, d.qvel) "
            "(or mjx.put_data(model, d))"
        )
    if not isinstance(data, mjx.Data):
        raise ConfigurationError(
            f"solve takes an mjx.Data (controller.make_data(qpos, qvel)), got {type(data).__name__}"
        )
    for field, size in (("qpos", model.nq), ("qvel", model.nv)):
        shape = np.shape(getattr(data, field))
        if shape != (size,):
            raise ShapeError(
                f"data.{field} has shape {shape}; this model has {field} of shape ({size},) "
                "(for a batch, jax.vmap the solve over data)"
            )


class ControllerBase:
    """Builder: ``add_task``, ``add_constraint``, then :meth:`build`."""

    allowed_variables: tuple[str, ...] = ()

    def __init__(self, ctx, options: SolverOptions):
        if not isinstance(options, SolverOptions):
            raise ArgumentTypeError(f"options must be a qpjax.SolverOptions, got {type(options).__name__}")
        self.ctx = ctx
        self.options = options
        self.spec = ControllerSpec()
        self._built = False

    def _check_open(self):
        if self._built:
            raise UsageError("the controller is built; its structure is static. Make a new one to change it")

    def _check_variable(self, who: str, var: str):
        if var not in self.allowed_variables:
            raise ConfigurationError(
                f"{who} needs variable {var!r}, which {type(self).__name__} does not have "
                f"(it has {', '.join(self.allowed_variables)})"
            )

    def add_task(self, name: str, task: Task, priority: int = 0, weight: float = 1.0) -> ControllerBase:
        """Add ``task`` at ``priority`` (0 is the highest; gaps allowed) with ``weight``
        (its default; the weight is a traced param)."""
        self._check_open()
        self.spec.check_name(name)
        if not isinstance(task, Task):
            raise ArgumentTypeError(f"task {name!r} must be a qpjax.tasks.Task, got {type(task).__name__}")
        if isinstance(priority, bool) or not isinstance(priority, (int, np.integer)) or priority < 0:
            raise ConfigurationError(
                f"task {name!r}: priority must be an int >= 0 (0 is the highest), got {priority!r}"
            )
        prio = int(priority)
        w = np.asarray(weight, np.float64)
        if not np.all(np.isfinite(w)) or np.any(w < 0):
            raise ConfigurationError(f"task {name!r}: weight must be finite and >= 0, got {weight!r}")
        for var in task.variables:
            self._check_variable(f"task {name!r} ({type(task).__name__})", var)
        task = copy.copy(task)  # the controller's own: what bind resolves is kept per controller
        task.bind(self.ctx)
        _check_params_protocol(f"task {name!r}", task, self.ctx, ("weight", "active"))
        self.spec.tasks[name] = TaskEntry(task, prio)
        self.spec.default_weights[name] = float(w) if w.ndim == 0 else w
        return self

    def add_constraint(self, name: str, constraint: Constraint) -> ControllerBase:
        """Add a hard constraint; it holds on every level."""
        self._check_open()
        self.spec.check_name(name)
        if not isinstance(constraint, Constraint):
            raise ArgumentTypeError(
                f"constraint {name!r} must be a qpjax.constraints.Constraint, got {type(constraint).__name__}"
            )
        for var in constraint.variables:
            self._check_variable(f"constraint {name!r} ({type(constraint).__name__})", var)
        constraint = copy.copy(constraint)  # the controller's own, as for tasks
        constraint.bind(self.ctx)
        _check_params_protocol(f"constraint {name!r}", constraint, self.ctx, ("active",))
        self.spec.constraints[name] = constraint
        return self

    def _close(self):
        """Checks before :meth:`build`; from here on the structure is static."""
        self._check_open()
        if not self.spec.tasks:
            raise ConfigurationError("add at least one task before build()")
        self._built = True


def _check_params_protocol(who: str, element, ctx, fields: tuple[str, ...]) -> None:
    """An element's default params: a ``NamedTuple`` with ``fields`` (the contract of
    :class:`qpjax.tasks.Task` and :class:`qpjax.constraints.Constraint`)."""
    params = element.default_params(ctx)
    have = getattr(params, "_fields", None)
    if have is None:
        raise ConfigurationError(
            f"{who} ({type(element).__name__}): default_params must return a NamedTuple, got {type(params).__name__}"
        )
    missing = [f for f in fields if f not in have]
    if missing:
        raise ConfigurationError(
            f"{who} ({type(element).__name__}): its params {type(params).__name__} lack {', '.join(missing)} "
            f"(every {'task' if 'weight' in fields else 'constraint'}'s params have {', '.join(fields)})"
        )


class BuiltController:
    """What a built controller shares: the static structure taken from its
    builder, the controller's copy of the model on the device, default params
    and ``mjx.Data``. Subclasses add ``kinematics`` and the pure ``solve``.

    Attributes:
        model: the user's ``mujoco.MjModel``.
        mjx_model: ``mjx.Model`` of :func:`qpjax.kinematics.controller_model`
            (the copy with what the controller does not need made MJX-compatible).
        variables: the stacked QP variables (:class:`qpjax.variables.Variables`).
        spec: tasks, constraints and their priorities.
        options: :class:`qpjax.SolverOptions`.
    """

    def __init__(self, builder: ControllerBase, variables: Variables):

        self.ctx, self.spec, self.options, self.variables = builder.ctx, builder.spec, builder.options, variables
        self.model = builder.ctx.model
        self._device_model = {}  # jax_enable_x64 -> mjx.Model (its integer and float widths follow the flag)
        self.mjx_model  # noqa: B018  (put now, for the flag as it is)
        self.frames = tuple(self.ctx.frames.values())
        self._defaults = default_params(self.spec, self.ctx)

    def frame_index(self, name: str) -> int:
        """Index of frame ``name`` into the command's kinematics (``pos``/``rot``):
        a body or site that one of the controller's tasks or constraints uses."""
        if name not in self.ctx.frames:
            raise ConfigurationError(
                f"frame {name!r} is not used by this controller's tasks or constraints; "
                f"its frames: {', '.join(self.ctx.frames)}"
            )
        return self.ctx.frame_index(name)

    @property
    def mjx_model(self) -> mjx.Model:
        """The device copy of the model, put again if ``jax_enable_x64`` changed
        since (its arrays' widths follow the flag)."""
        x64 = bool(jax.config.jax_enable_x64)
        if x64 not in self._device_model:
            with jax.ensure_compile_time_eval():  # concrete arrays, also when first asked inside a trace
                self._device_model[x64] = kinematics.put_model(kinematics.controller_model(self.model))
        return self._device_model[x64]

    def init_params(self, dtype: jnp.dtype | type | None = None) -> dict:
        """Default params: ``{name: NamedTuple}`` of arrays (targets at ``qpos0``,
        weights as added, limits from the model), in ``dtype`` (default: jax's
        default float)."""
        return as_arrays(self._defaults, dtype)

    def make_data(self, qpos: jax.Array | None = None, qvel: jax.Array | None = None) -> mjx.Data:
        """An ``mjx.Data`` of this model with ``qpos``/``qvel`` set (defaults:
        ``qpos0``, 0), in the dtype of ``qpos``."""
        return data_at(self.mjx_model, qpos, qvel)

    def _params(self, params: dict, dtype) -> dict:
        """``params`` checked against :meth:`init_params`'s structure, cast to ``dtype``."""
        check_params(self._defaults, params)
        return as_arrays(params, dtype)

    def _safe_inputs(self, params: dict, data: mjx.Data) -> tuple[dict, mjx.Data, dict, jax.Array]:
        """``(params, data, params_finite, state_finite)``: every NaN entry of
        ``params`` replaced by its default (``±inf`` is a value, an unbounded
        limit; where it is none, the level it reaches is not finite), a non-finite ``qpos``/``qvel`` by
        ``qpos0`` and zero velocity (and a quaternion target of norm below
        :data:`qpjax.rotation.MIN_QUATERNION_NORM` likewise), before anything
        is computed from them (a NaN
        seen by the kinematics or a rotation makes every gradient through it NaN,
        also where the command does not use it). ``params_finite`` says, per
        element, whether its params were finite; the lowering marks those
        elements' rows invalid, so the status is as if the NaN had been seen."""
        _startup.warn_at_first_solve()
        check_data(self.model, data)
        dtype = data.qpos.dtype
        params = self._params(params, dtype)
        check_values(params)
        defaults = as_arrays(self._defaults, dtype)
        finite, safe = {}, {}
        for name, p in params.items():
            ok = jnp.all(jnp.stack([~jnp.any(jnp.isnan(a)) for a in jax.tree.leaves(p)]))
            # an active flag outside [0, 1] is no flag: the element stays on, invalid
            in_range = jnp.all((jnp.asarray(p.active) >= 0) & (jnp.asarray(p.active) <= 1))
            ok &= in_range
            p = p._replace(active=jnp.where(in_range, p.active, 1.0))
            p = jax.tree.map(lambda a, d: jnp.where(jnp.isnan(a), d, a), p, defaults[name])
            for field in getattr(type(p), "quaternion_fields", ()):  # a zero quaternion is no rotation
                q_ok = rotation.quaternion_valid(getattr(p, field))
                ok &= q_ok
                p = p._replace(**{field: jnp.where(q_ok, getattr(p, field), getattr(defaults[name], field))})
            finite[name], safe[name] = ok, p
        params = safe
        state_ok = jnp.all(jnp.isfinite(data.qpos)) & jnp.all(jnp.isfinite(data.qvel))
        qpos0 = jnp.asarray(self.model.qpos0, dtype)
        data = data.replace(
            qpos=jnp.where(state_ok, data.qpos, qpos0), qvel=jnp.where(state_ok, data.qvel, jnp.zeros_like(data.qvel))
        )
        return params, data, finite, state_ok

    def _limited(self, params: dict, state, state_ok, levels, sol) -> LimitedSolution:
        """``sol`` with the command limits of the constraints (:meth:`_within_limits`)
        checked on each level's answer: the levels solved are the leading levels
        that the hierarchy solved *and* whose answer is within the limits, and the
        command is the deepest of those (a lower level's answer beyond a limit
        gives the level above's, ``PARTIAL_SOLUTION_FOUND``, not a stopped
        robot). With none, the hierarchy's uncertified level-0 iterate where it
        is within the limits, else the fallback."""
        L = sol.level_x.shape[0]
        within = jnp.stack([self._within_limits(params, state, sol.level_x[k]) for k in range(L)])
        ok = sol.level_solved & within & state_ok
        num = jnp.sum(jnp.cumprod(ok.astype(jnp.int32))).astype(sol.num_levels_solved.dtype)
        uncertified = (num == 0) & sol.uncertified & state_ok & self._within_limits(params, state, sol.x)
        x = jnp.where(uncertified, sol.x, jnp.zeros_like(sol.x))
        for k in range(L):
            x = jnp.where(num > k, sol.level_x[k], x)
        status = jnp.where(
            num == L,
            Status.SOLUTION_FOUND,
            jnp.where(num > 0, Status.PARTIAL_SOLUTION_FOUND, Status.NO_SOLUTION),
        ).astype(sol.status.dtype)
        sent = (num > 0) | uncertified
        level_solved = ok & (jnp.arange(L) < num)
        return LimitedSolution(x, status, num, level_solved, level_task_errors(levels, x), uncertified, sent)

    def _within_limits(self, params: dict, state, x: jax.Array) -> jax.Array:
        """Whether the command ``x`` meets every active constraint's
        :class:`~qpjax.constraints.base.CommandLimits` in its own units, to
        ``1e-3`` of the limit in float32 (``1e-6`` in float64)."""
        tol = 1e-3 if jnp.finfo(x.dtype).bits <= 32 else 1e-6
        ok = jnp.bool_(True)
        for name, c in self.spec.constraints.items():
            lim = c.command_limits(params[name], state)
            if lim is None or lim.variable not in self.variables:
                continue
            value = self.variables.get(x, lim.variable)[np.asarray(lim.idx)] + lim.offset
            size = lambda a: jnp.where(jnp.isfinite(a), jnp.abs(a), 0.0)
            margin = tol * jnp.maximum(size(lim.lower), size(lim.upper)) + jnp.finfo(x.dtype).tiny
            beyond = (value > lim.upper + margin) | (value < lim.lower - margin)
            ok &= (jnp.asarray(params[name].active) <= 0) | ~jnp.any(beyond)
        return ok


class LimitedSolution(NamedTuple):
    """A hierarchy's solution with the constraints' command limits applied
    (:meth:`Controller._limited`): ``x`` the command, and its status, levels
    solved, per-level flags, task errors at ``x`` and ``uncertified``."""

    x: jax.Array
    status: jax.Array
    num_levels_solved: jax.Array
    level_solved: jax.Array
    task_error: jax.Array
    uncertified: jax.Array
    sent: jax.Array  # bool: x is a command to send (else the safe fallback is)


def used_variables(spec: ControllerSpec, order: tuple[str, ...]) -> tuple[str, ...]:
    used = {v for e in spec.tasks.values() for v in e.task.variables}
    used |= {v for c in spec.constraints.values() for v in c.variables}
    return tuple(v for v in order if v in used)


def default_params(spec: ControllerSpec, ctx) -> dict:
    params = {}
    for name, entry in spec.tasks.items():
        p = entry.task.default_params(ctx)
        params[name] = p._replace(weight=np.asarray(spec.default_weights[name], np.float64), active=np.asarray(1.0))
    for name, c in spec.constraints.items():
        params[name] = c.default_params(ctx)._replace(active=np.asarray(1.0))
    return params


def data_at(mjx_model: mjx.Model, qpos: jax.Array | None = None, qvel: jax.Array | None = None) -> mjx.Data:
    """An ``mjx.Data`` of ``mjx_model`` with ``qpos``/``qvel`` set (defaults: ``qpos0``, 0).

    Its floating-point fields take the dtype of ``qpos`` when given (float32
    ``qpos`` gives a float32 state also under ``jax_enable_x64``)."""
    d = kinematics.blank_data(mjx_model)
    for name, value, size in (("qpos", qpos, mjx_model.nq), ("qvel", qvel, mjx_model.nv)):
        if value is not None and np.shape(value) != (size,):
            raise ShapeError(
                f"{name} has shape {np.shape(value)}; this model's is ({size},) "
                "(for a batch, jax.vmap(controller.make_data))"
            )
    if qpos is not None:
        qpos = jnp.asarray(qpos)
        if jnp.issubdtype(qpos.dtype, jnp.floating) and qpos.dtype != d.qpos.dtype:
            d = jax.tree.map(lambda a: a.astype(qpos.dtype) if jnp.issubdtype(a.dtype, jnp.floating) else a, d)
        d = d.replace(qpos=jnp.asarray(qpos, d.qpos.dtype))
    if qvel is not None:
        d = d.replace(qvel=jnp.asarray(qvel, d.qvel.dtype))
    return d


def as_arrays(params: dict, dtype=None) -> dict:
    """``params`` as jax arrays of ``dtype`` (default: jax's default float). A
    float64 request without ``jax_enable_x64`` gives float32, with one warning
    that says so (not one per array)."""
    default = jnp.zeros(()).dtype  # float32, or float64 under jax_enable_x64
    dtype = jnp.dtype(dtype or default)
    if dtype == jnp.float64 and default != jnp.float64:
        warnings.warn(
            "float64 params without jax_enable_x64 are float32: set jax.config.update('jax_enable_x64', True) "
            "(before building the controller) for float64",
            UserWarning,
            stacklevel=3,
        )
        dtype = jnp.dtype(jnp.float32)
    return jax.tree.map(lambda a: jnp.asarray(a, dtype), params)


class LoweredHierarchy(NamedTuple):
    """A controller's hierarchy at one state: what :func:`qpjax.solve_hierarchy` gets.

    Attributes:
        levels: highest priority first, each a list of :class:`LeastSquares`.
        inequalities: the constraints' rows, one :class:`Inequality` per constraint.
        equalities: the controller's own equalities (dynamics consistency).
    """

    levels: list
    inequalities: list
    equalities: tuple


def _element_output(name: str, params, compute):
    """``compute()``, an element's terms or rows; a shape mismatch inside it (a
    per-joint or per-row param of the wrong length) raised as a
    :class:`ShapeError` that names the element and its params' shapes."""
    try:
        out = compute()
        return out if hasattr(out, "_fields") else list(out)  # a generator runs inside the try
    except (TypeError, ValueError) as e:
        if isinstance(e, ShapeError) or not any(w in str(e) for w in ("shape", "broadcast", "dimension")):
            raise
        shapes = ", ".join(f"{f}={np.shape(v)}" for f, v in zip(params._fields, params))
        raise ShapeError(
            f"params[{name!r}] do not fit its rows ({shapes}): a per-joint or per-row value needs one "
            f"entry per joint or row of the element, as init_params() has. ({e})"
        ) from None


def lower(
    spec: ControllerSpec, variables: Variables, params: dict, state, equalities=(), valid: dict | None = None
) -> LoweredHierarchy:
    """Lower every task and constraint to hierarchy terms over the stacked variables.

    An element whose ``params.active`` is 0 contributes no rows: a task's rows
    become ``0 · x ≈ 0`` (no cost, nothing frozen for the levels below), a
    constraint's ``0 · x ≤ +inf`` (no constraint); a level left with no active
    task is then solved by the levels above's answer. The flag is traced, so
    switching an element on or off never recompiles. ``valid``: per element,
    whether its inputs were finite; an invalid element's targets (or limits)
    are NaN, so its level is not solved."""
    dtype = state.kin.pos.dtype
    ok = (lambda name: valid[name]) if valid is not None else (lambda name: True)
    prioritized = []
    for name, entry in spec.tasks.items():
        on = jnp.asarray(params[name].active) > 0
        for term in _element_output(name, params[name], lambda: entry.task.terms(params[name], state)):
            m = term.b.shape[0]
            A = jnp.where(on, variables.assemble(term.blocks, m, dtype), 0.0)
            b = jnp.where(ok(name), term.b, jnp.nan)
            prio = entry.priority + term.local_priority
            prioritized.append((prio, LeastSquares(A, jnp.where(on, b, 0.0), term.weight)))
    if not prioritized:
        raise ConfigurationError("the controller has no task")
    inequalities = []
    for name, c in spec.constraints.items():
        on = jnp.asarray(params[name].active) > 0
        rows = _element_output(name, params[name], lambda: c.rows(params[name], state))
        G = jnp.where(on, variables.assemble(rows.blocks, rows.h.shape[0], dtype), 0.0)
        h = jnp.where(ok(name), rows.h, jnp.nan)
        inequalities.append(Inequality(G, jnp.where(on, h, jnp.inf)))
    return LoweredHierarchy(levels_by_priority(prioritized), inequalities, tuple(equalities))
