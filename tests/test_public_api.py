"""The public API is typed: every function, method and constructor that
``qpjax`` exports (and the built controllers' methods, rotations, sharding, and
every public function and class of :mod:`qpjax.tasks`, :mod:`qpjax.constraints`
and :mod:`qpjax.solver` with their submodules) annotates its parameters and its
return type (``py.typed`` ships them)."""

import importlib
import inspect
import pkgutil

import qpjax
from qpjax.constraints import Constraint
from qpjax.controllers.auv import BuiltAUVController
from qpjax.controllers.kinematic_tree import BuiltKinematicTreeController
from qpjax.tasks import Task

# walked with every submodule; none is skipped (pallas_ipm imports
# jax.experimental.pallas, which imports on every platform: it only lowers on GPUs)
PACKAGES = ("qpjax.tasks", "qpjax.constraints", "qpjax.solver")


def _modules(name):
    """The package ``name`` and every module below it."""
    pkg = importlib.import_module(name)
    yield pkg
    for info in pkgutil.iter_modules(pkg.__path__, prefix=f"{name}."):
        if info.ispkg:
            yield from _modules(info.name)
        else:
            yield importlib.import_module(info.name)


def _function(obj):
    """The Python function behind ``obj`` (through ``functools.wraps`` and jax's
    ``custom_jvp`` / ``custom_vjp``, which keep it as ``__wrapped__``), or None."""
    if inspect.isclass(obj) or not callable(obj):
        return None
    f = inspect.unwrap(obj)
    return f if inspect.isfunction(f) else None


def _methods(cls):
    """``(name, function)`` of the public methods (properties' getters included)
    and ``__init__`` that ``cls`` and its qpjax bases define (a private base's
    public methods are the subclass's API), each named by the class that defines
    it: not those of ``object``, builtins or NamedTuple/tuple machinery."""
    for base in cls.__mro__:
        if not base.__module__.startswith("qpjax"):
            continue
        for m, attr in vars(base).items():
            if m.startswith("_") and m != "__init__":
                continue
            if isinstance(attr, (staticmethod, classmethod)):
                attr = attr.__func__
            elif isinstance(attr, property):
                attr = attr.fget
            f = _function(attr)
            if f is not None:
                yield f"{base.__module__}.{base.__qualname__}.{m}", f


def _public_callables():
    seen = set()

    def once(who, f):
        if id(f) not in seen:
            seen.add(id(f))
            yield who, f

    for name in qpjax.__all__:
        obj = getattr(qpjax, name)
        if inspect.isfunction(obj):
            yield from once(name, obj)
        elif inspect.isclass(obj) and not issubclass(obj, (tuple, int)):  # NamedTuples and enums: generated
            for m, f in inspect.getmembers(obj, inspect.isfunction):
                if not m.startswith("_") or m == "__init__":
                    yield from once(f"{name}.{m}", f)
    for cls in (BuiltKinematicTreeController, BuiltAUVController):
        for m, f in inspect.getmembers(cls, inspect.isfunction):
            if not m.startswith("_"):
                yield from once(f"{cls.__name__}.{m}", f)
    for mod in (qpjax.rotation, qpjax.sharding):
        for m, f in inspect.getmembers(mod, inspect.isfunction):
            if f.__module__ == mod.__name__ and not m.startswith("_"):
                yield from once(f"{mod.__name__}.{m}", f)
    for cls in (Task, Constraint):  # the abstract bases: the contract every subclass overrides
        for who, f in _methods(cls):
            yield from once(who, f)
    for package in PACKAGES:
        for mod in _modules(package):
            for m, obj in vars(mod).items():
                if m.startswith("_"):
                    continue
                if inspect.isclass(obj):
                    if obj.__module__ != mod.__name__ or issubclass(obj, (tuple, int)):
                        continue  # imported, or a NamedTuple / enum (generated)
                    for who, f in _methods(obj):
                        yield from once(who, f)
                else:
                    f = _function(obj)
                    if f is not None and f.__module__ == mod.__name__:
                        yield from once(f"{mod.__name__}.{m}", f)


def test_public_api_is_annotated():
    missing = []
    for who, fn in _public_callables():
        sig = inspect.signature(fn)
        for p, v in sig.parameters.items():
            if p not in ("self", "cls") and v.kind not in (v.VAR_POSITIONAL, v.VAR_KEYWORD):
                if v.annotation is inspect.Parameter.empty:
                    missing.append(f"{who}({p})")
        if sig.return_annotation is inspect.Signature.empty:
            missing.append(f"{who} -> ?")
    assert not missing, missing
    assert len(list(_public_callables())) > 20  # the walk found the API


def test_public_api_walk_covers_tasks_constraints_solver():
    names = {f"{f.__module__}.{f.__qualname__}" for _, f in _public_callables()}
    for who in (
        "qpjax.tasks.base.Task.terms",
        "qpjax.constraints.base.Constraint.rows",
        "qpjax.tasks.body.BodyPoseTask.default_params",
        "qpjax.tasks.body._BodyTask.jacobian",  # a public method of a private base
        "qpjax.constraints.joint.JointForceConstraint.command_limits",
        "qpjax.solver.nullspace.decompose",  # a jax.custom_jvp
        "qpjax.solver.qp.solve_qp",
        "qpjax.solver.hierarchy.solve_hierarchy",  # through functools.wraps
    ):
        assert who in names, who
